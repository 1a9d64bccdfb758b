"""Rule chart_table: the colour chart's semi-infinite patch R(alpha, g), once per setup."""

from stepedge.pipeline.chart import chart_table_stage
from stepedge.pipeline.stage import run_stage

run_stage(snakemake, chart_table_stage)
