# Setup sensitivity study (paper Sect. 6.1, Fig. 11): a second dictionary at g = 0.4 over a dense
# (mu, alpha) grid shown over (mu_a, mu_s), per thickness with +/- differential profiles along seven
# setup parameters, then Eq. 2 distances, the ranking and the calibration advice.


rule robustness_render:
    input:
        calibration=PLAN.dictionary_calibration,
        reflector=PLAN.dictionary_reflector,
    output:
        records="results/robustness/records/t{thickness}mm.npz",
    log:
        "results/logs/robustness_render/t{thickness}mm.log",
    wildcard_constraints:
        thickness=r"[0-9.]+",
    conda:
        "../../envs/stepedge.yaml"
    threads: PLAN.render_threads
    resources:
        mem_mb=PLAN.render_mem_mb,
        runtime=PLAN.robustness_runtime,
    params:
        config=PLAN.params("setup", "render", "robustness"),
        version=code_version("stepedge.pipeline.robustness_render"),
    script:
        "../../scripts/robustness_render.py"


rule robustness_analyse:
    input:
        calibration=PLAN.dictionary_calibration,
        reflector=PLAN.dictionary_reflector,
        records=expand(
            "results/robustness/records/t{thickness}mm.npz",
            thickness=PLAN.robustness_thicknesses,
        ),
    output:
        distances="results/robustness/distances.csv",
        figure=report(
            "results/robustness/fig11_robustness.png",
            caption="../report/robustness_fig11.rst",
            category="Robustness",
        ),
        ranking_csv=report(
            "results/robustness/ranking.csv",
            caption="../report/robustness_ranking.rst",
            category="Robustness",
        ),
        ranking_md=report(
            "results/robustness/ranking.md",
            caption="../report/robustness_ranking.rst",
            category="Robustness",
        ),
        advice_md=report(
            "results/robustness/advice.md",
            caption="../report/robustness_advice.rst",
            category="Robustness",
        ),
        advice_json="results/robustness/advice.json",
    log:
        "results/logs/robustness_analyse.log",
    conda:
        "../../envs/stepedge.yaml"
    threads: 1
    resources:
        mem_mb=4000,
        runtime=20,
    params:
        config=PLAN.params("setup", "render", "fit", "robustness"),
        version=code_version("stepedge.pipeline.robustness_analysis"),
    script:
        "../../scripts/robustness_analyse.py"
