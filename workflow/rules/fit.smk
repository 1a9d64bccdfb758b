# The measurement (paper Sect. 4.2, 5.6, 6): gamma (Eq. 3) and g (Eq. 4) are global, over every
# material and channel; each material is then fitted at them (Eq. 1) with its Fig. 9 and Fig. 10
# and the similarity-theory check (Eq. 5-7); the tables gather all materials.


rule fit_global:
    input:
        store="results/dictionary/dictionary.zarr",
        calibration=PLAN.dictionary_calibration,
        reflector=PLAN.dictionary_reflector,
        line_spread=PLAN.blur_calibration,
        profiles=expand(
            "results/materials/{material}/profiles.csv", material=PLAN.materials
        ),
    output:
        measurement="results/fit/measurement.json",
        gamma=report(
            "results/fit/fig8_gamma.png",
            caption="../report/fig8_gamma.rst",
            category="Fit",
        ),
    log:
        "results/logs/fit_global.log",
    conda:
        "../../envs/stepedge.yaml"
    threads: 1
    resources:
        mem_mb=PLAN.fit_mem_mb,
        runtime=20,
    params:
        config=PLAN.params(
            "setup",
            "grid",
            "render",
            "fit",
            "materials",
            "profile.interpolation_order",
        ),
        materials=PLAN.materials,
        version=code_version("stepedge.pipeline.fit"),
    script:
        "../../scripts/fit_global.py"


rule fit_material:
    input:
        store="results/dictionary/dictionary.zarr",
        calibration=PLAN.dictionary_calibration,
        reflector=PLAN.dictionary_reflector,
        profiles="results/materials/{material}/profiles.csv",
        measurement="results/fit/measurement.json",
    output:
        fit="results/materials/{material}/fit.json",
        similarity="results/materials/{material}/similarity.json",
        fig9=report(
            "results/materials/{material}/fig9_best_fit.png",
            caption="../report/fig9_best_fit.rst",
            category="Fit",
            subcategory="{material}",
        ),
        fig10=report(
            "results/materials/{material}/fig10_distance_maps.png",
            caption="../report/fig10_distance_maps.rst",
            category="Validation",
            subcategory="{material}",
        ),
    log:
        "results/logs/fit_material/{material}.log",
    conda:
        "../../envs/stepedge.yaml"
    threads: 1
    resources:
        mem_mb=PLAN.fit_mem_mb,
        runtime=20,
    params:
        config=PLAN.params("setup", "grid", "render", "fit", "materials"),
        version=code_version("stepedge.pipeline.fit"),
    script:
        "../../scripts/fit_material.py"


rule tables:
    input:
        **PLAN.provenance_inputs,
        **PLAN.chart_tables_input,
        measurement="results/fit/measurement.json",
        fits=expand("results/materials/{material}/fit.json", material=PLAN.materials),
        store="results/dictionary/dictionary.zarr",
    output:
        **PLAN.spectral_outputs,
        csv=report(
            "results/table1.csv",
            caption="../report/table1.rst",
            category="Results",
        ),
        markdown=report(
            "results/table1.md",
            caption="../report/table1_md.rst",
            category="Results",
        ),
        json="results/table1.json",
        free="results/table1_free_g.csv",
        runner_up="results/runner_up.csv",
        media_json="results/mitsuba/media.json",
        media_xml="results/mitsuba/media.xml",
        media_pbrt="results/pbrt/media.pbrt",
    log:
        "results/logs/tables.log",
    conda:
        "../../envs/stepedge.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        config=PLAN.params("export", "material_codes", "bands"),
        provenance_config=PLAN.provenance_config,
        version=code_version("stepedge.pipeline.fit"),
    script:
        "../../scripts/tables.py"
