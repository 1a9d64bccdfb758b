"""Rule setup_stamp: the setup digest the dictionary's shards are rendered for, ``results/dictionary/setup.json``."""

from __future__ import annotations

from typing import TYPE_CHECKING

from stepedge.formats.setup_stamp import write_setup_stamp

if TYPE_CHECKING:
    from stepedge.pipeline.stage import Rule

__all__ = ["setup_stamp_stage"]


def setup_stamp_stage(rule: Rule) -> None:
    """Write ``params["digest"]`` to ``output["stamp"]``."""
    write_setup_stamp(rule.output["stamp"], rule.params["digest"])
