"""Rule assemble_dictionary: check every shard and write the Zarr dictionary store."""

from stepedge.dictionary import assemble_store
from stepedge.pipeline import effective_config
from stepedge.workflow import run_logged

run_logged(snakemake, lambda: assemble_store(  # noqa: F821
    effective_config(snakemake.params.config, (snakemake.input.calibration or [None])[0]),  # noqa: F821
    list(snakemake.input.shards), snakemake.output.store))  # noqa: F821
