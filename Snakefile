from snakemake.utils import min_version

min_version("9.0")


configfile: "config/config.yaml"


include: "workflow/rules/common.smk"
include: "workflow/rules/dictionary.smk"
include: "workflow/rules/calibration.smk"
include: "workflow/rules/profiles.smk"
include: "workflow/rules/fit.smk"
include: "workflow/rules/validation.smk"
include: "workflow/rules/robustness.smk"


rule all:
    default_target: True
    input:
        PLAN.default_targets,
