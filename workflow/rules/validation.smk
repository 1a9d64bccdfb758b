# Validation (paper Sect. 6.1): the fitted parameters rendered back in the virtual setup over the
# measured profiles (the thin-material validation). The similarity-theory check comes with each
# material's fit (fit.smk).


rule render_back:
    input:
        calibration=PLAN.dictionary_calibration,
        reflector=PLAN.dictionary_reflector,
        fit="results/materials/{material}/fit.json",
        profiles="results/materials/{material}/profiles.csv",
    output:
        rendered="results/materials/{material}/rendered_back.csv",
        agreement="results/materials/{material}/rendered_back_agreement.csv",
        figure=report(
            "results/materials/{material}/fig4_render_back.png",
            caption="../report/fig4_render_back.rst",
            category="Validation",
            subcategory="{material}",
        ),
    log:
        "results/logs/render_back/{material}.log",
    conda:
        "../../envs/stepedge.yaml"
    threads: PLAN.render_threads
    resources:
        mem_mb=PLAN.render_mem_mb,
        runtime=PLAN.render_runtime_min,
    params:
        config=PLAN.params("setup", "render"),
        version=code_version("stepedge.pipeline.validation"),
    script:
        "../../scripts/render_back.py"
