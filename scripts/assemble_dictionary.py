"""Rule assemble_dictionary: check every shard and write the Zarr dictionary store."""

from stepedge.config import load_config
from stepedge.dictionary import assemble_store
from stepedge.workflow import run_logged

run_logged(snakemake, lambda: assemble_store(load_config(snakemake.params.config),  # noqa: F821
                                             list(snakemake.input.shards), snakemake.output.store))  # noqa: F821
