# Calibration (paper Sect. 5.2): camera linearity on the colour checker's neutral patches, the flat
# field (Fig. 6), and the bare reflector's albedos and the pixel footprint.


rule calibrate:
    input:
        **PLAN.calibration_files,
        response=PLAN.calibration_response,
    output:
        calibration="results/calibration/calibration.json",
        flat_field="results/calibration/flat_field.npz",
        linearity=report(
            "results/calibration/linearity.png",
            caption="../report/linearity.rst",
            category="Calibration",
        ),
        flat_field_figure=report(
            "results/calibration/fig6_flat_field.png",
            caption="../report/fig6_flat_field.rst",
            category="Calibration",
        ),
    log:
        "results/logs/calibrate.log",
    conda:
        "../../envs/stepedge.yaml"
    threads: 1
    resources:
        mem_mb=4000,
        runtime=10,
    params:
        config=PLAN.params("calibration", "calibration_sheet"),
        content=PLAN.calibration_content,
        reflector=PLAN.calibration_reflector,
        version=code_version("stepedge.pipeline.calibration"),
    script:
        "../../scripts/calibrate.py"
