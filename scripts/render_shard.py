"""Rule render_shard: render the records of one dictionary shard (with the calibrated reflector
albedos when setup.reflector.albedo_source is 'calibration')."""

from stepedge.dictionary import render_shard
from stepedge.pipeline import effective_config
from stepedge.workflow import run_logged

run_logged(snakemake, lambda: render_shard(  # noqa: F821
    effective_config(snakemake.params.config, (snakemake.input.calibration or [None])[0]),  # noqa: F821
    int(snakemake.wildcards.shard), snakemake.output.shard))  # noqa: F821
