"""Rule fit_chart: the channels the step edge left flat, fitted with the colour chart's patches."""

from stepedge.pipeline.chart import fit_chart_stage
from stepedge.pipeline.stage import run_stage

run_stage(snakemake, fit_chart_stage)
