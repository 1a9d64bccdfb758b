"""Rule render_shard: render the records of one dictionary shard."""

from stepedge.config import load_config
from stepedge.dictionary import render_shard
from stepedge.workflow import run_logged

run_logged(snakemake, lambda: render_shard(load_config(snakemake.params.config),  # noqa: F821
                                           int(snakemake.wildcards.shard), snakemake.output.shard))  # noqa: F821
