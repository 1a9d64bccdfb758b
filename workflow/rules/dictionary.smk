# The material dictionary (paper Sect. 5.3): shards of records rendered in the virtual setup,
# assembled into one chunked Zarr v3 store, and a Fig. 7-style overview.


# The setup stamp records the setup digest the shards are rendered for: the scheduling process removes
# it when a shard or the store records another one (stepedge.pipeline.preflight.check_dictionary_setup),
# and every shard is rendered again.
rule setup_stamp:
    output:
        stamp="results/dictionary/setup.json",
    log:
        "results/logs/setup_stamp.log",
    localrule: True
    conda:
        "../../envs/stepedge.yaml"
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    params:
        digest=PLAN.digest,
        version=code_version("stepedge.pipeline.setup_stamp"),
    script:
        "../../scripts/setup_stamp.py"


rule render_shard:
    input:
        calibration=PLAN.dictionary_calibration,
        setup="results/dictionary/setup.json",
    output:
        shard="results/dictionary/shards/shard-{shard}.npz",
    log:
        "results/logs/render_shard/shard-{shard}.log",
    conda:
        "../../envs/stepedge.yaml"
    threads: PLAN.render_threads
    resources:
        mem_mb=PLAN.render_mem_mb,
        runtime=PLAN.render_runtime_min,
    params:
        config=PLAN.params("setup", "grid", "render"),
        digest=PLAN.digest,
        version=code_version("stepedge.pipeline.render_shard"),
    script:
        "../../scripts/render_shard.py"


rule assemble_dictionary:
    input:
        shards=PLAN.shard_paths,
        calibration=PLAN.dictionary_calibration,
    output:
        store=directory("results/dictionary/dictionary.zarr"),
    log:
        "results/logs/assemble_dictionary.log",
    conda:
        "../../envs/stepedge.yaml"
    threads: 1
    resources:
        mem_mb=PLAN.assemble_mem_mb,
        runtime=10,
    params:
        config=PLAN.params("setup", "grid", "render"),
        digest=PLAN.digest,
        version=code_version("stepedge.pipeline.dictionary"),
    script:
        "../../scripts/assemble_dictionary.py"


rule plot_dictionary:
    input:
        store="results/dictionary/dictionary.zarr",
    output:
        figure=report(
            "results/dictionary/fig7_dictionary.png",
            caption="../report/fig7_dictionary.rst",
            category="Dictionary",
        ),
    log:
        "results/logs/plot_dictionary.log",
    conda:
        "../../envs/stepedge.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        version=code_version("stepedge.pipeline.dictionary"),
    script:
        "../../scripts/plot_dictionary.py"
