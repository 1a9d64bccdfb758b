"""Rule render_shard: the records of one dictionary shard (paper Sect. 5.3)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from stepedge.formats.store import write_shard
from stepedge.pipeline.common import effective_config
from stepedge.render.dictionary import render_shard, setup_digest

if TYPE_CHECKING:
    from stepedge.pipeline.stage import Rule

__all__ = ["render_shard_stage"]


def render_shard_stage(rule: Rule) -> None:
    """Render shard ``wildcards["shard"]`` (with the calibrated reflector albedos of ``input["calibration"]``
    when ``albedo_source`` is calibration, the base albedos solved through ``input["reflector"]``, the
    bare print's response in air, for a glossy print's measured ones) and write it atomically to ``output["shard"]``."""
    config = effective_config(rule.params["config"], rule.path("calibration"), rule.path("reflector"))
    shard = render_shard(config, int(rule.wildcards["shard"]))
    write_shard(rule.output["shard"], shard, digest=setup_digest(config))
