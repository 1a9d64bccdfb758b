"""Rule reflector_response: the bare glossy print rendered in air, its reflectance factor as a
polynomial in the base albedo (cached once per setup)."""

from stepedge.pipeline.reflector import reflector_response_stage
from stepedge.pipeline.stage import run_stage

run_stage(snakemake, reflector_response_stage)
