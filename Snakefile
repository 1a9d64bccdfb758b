from snakemake.utils import min_version

from stepedge.pipeline.workflow import check_config_files_or_exit, retire_stale_outputs

min_version("9.0")

# Every configuration file is read strictly first: a syntax error or a key written twice stops the
# run naming the file and line (Snakemake's own reader keeps the last of two keys silently).
check_config_files_or_exit("config/config.yaml", workflow.overwrite_configfiles)


configfile: "config/config.yaml"


report: "workflow/report/workflow.rst"


include: "workflow/rules/common.smk"
include: "workflow/rules/dictionary.smk"
include: "workflow/rules/calibration.smk"
include: "workflow/rules/profiles.smk"
include: "workflow/rules/fit.smk"
include: "workflow/rules/validation.smk"
include: "workflow/rules/robustness.smk"
include: "workflow/rules/planning.smk"
include: "workflow/rules/chart.smk"


rule all:
    default_target: True
    input:
        PLAN.default_targets,


# A failed run leaves no earlier result looking current: the outputs of every job it had to redo
# but did not finish are removed (stepedge.pipeline.workflow.retire_stale_outputs); a plain rerun remakes them.
onerror:
    retire_stale_outputs(
        (job.rule.name, [str(f) for f in job.output])
        for job in workflow.dag.needrun_jobs()
    )
