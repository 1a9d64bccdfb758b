"""Rule reflector_response: the bare glossy print rendered in air once per setup, its response R(rho)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from stepedge.config import load_config
from stepedge.formats.reflector_response import write_reflector_response
from stepedge.render.bare_print import in_air_response

if TYPE_CHECKING:
    from stepedge.pipeline.stage import Rule

__all__ = ["reflector_response_stage"]


def reflector_response_stage(rule: Rule) -> None:
    """Render the bare print in air under the setup's light and camera (``params["config"]``: setup and
    render) and write its response to ``output["response"]``, atomically."""
    config = load_config(rule.params["config"])
    write_reflector_response(rule.output["response"], in_air_response(config.setup, config.render))
