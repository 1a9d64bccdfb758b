from snakemake.utils import min_version

min_version("9.0")


configfile: "config/config.yaml"


include: "workflow/rules/common.smk"
include: "workflow/rules/dictionary.smk"


rule all:
    default_target: True
    input:
        "results/dictionary/dictionary.zarr",
        "results/dictionary/fig7_dictionary.png",
