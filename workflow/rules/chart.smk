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


# The channels the step edge left flat (status flat_mu), fitted with the chart's patches together with
# their step edge (stepedge.fit.chart); the tables rule puts them in Table 1 (status from_chart).
rule fit_chart:
    input:
        unpack(PLAN.chart_fit_inputs),
        store="results/dictionary/dictionary.zarr",
        calibration=PLAN.dictionary_calibration,
        reflector=PLAN.dictionary_reflector,
        table="results/dictionary/chart_table.json",
        measurement="results/fit/measurement.json",
        fits=expand("results/materials/{material}/fit.json", material=PLAN.materials),
        profiles=expand(
            "results/materials/{material}/profiles.csv", material=PLAN.materials
        ),
    output:
        fit="results/fit/chart.json",
    log:
        "results/logs/fit_chart.log",
    conda:
        "../../envs/stepedge.yaml"
    threads: 1
    resources:
        mem_mb=PLAN.fit_mem_mb,
        runtime=30,
    params:
        config=PLAN.params(
            "setup",
            "grid",
            "render",
            "fit",
            "materials",
            "sample_input",
            "chart_sheet",
        ),
        materials=PLAN.materials,
        version=code_version("stepedge.pipeline.chart"),
    script:
        "../../scripts/fit_chart.py"
