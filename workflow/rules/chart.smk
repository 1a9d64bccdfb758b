# The colour chart (paper Sect. 6): the channels a step edge cannot resolve are fitted to a printed
# chart's patches. A patch is an optically thick print, scale-free in mu: one table R(alpha, g) per
# setup serves every recipe (stepedge.render.chart). Rendered only when chart_sheet is configured.


rule chart_table:
    output:
        table="results/dictionary/chart_table.json",
    log:
        "results/logs/chart_table.log",
    conda:
        "../../envs/stepedge.yaml"
    threads: 1
    resources:
        mem_mb=4000,
        runtime=30,
    params:
        config=PLAN.params("setup", "render", "grid.g"),
        version=code_version("stepedge.pipeline.chart"),
    script:
        "../../scripts/chart_table.py"
