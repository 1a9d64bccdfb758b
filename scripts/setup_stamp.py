"""Rule setup_stamp: record the setup digest the dictionary's shards are rendered for."""

from stepedge.pipeline.setup_stamp import setup_stamp_stage
from stepedge.pipeline.stage import run_stage

run_stage(snakemake, setup_stamp_stage)
