# The material dictionary (paper Sect. 5.3): shards of records rendered in the virtual setup,
# assembled into one chunked Zarr v3 store, and a Fig. 7-style overview.


# A glossy print's measured albedos are solved for its base through the bare print rendered in air,
# once per setup (stepedge.render.bare_print); a Lambertian print or a base given needs no render.
rule reflector_response:
    output:
        response="results/dictionary/reflector_response.json",
    log:
        "results/logs/reflector_response.log",
    conda:
        "../../envs/stepedge.yaml"
    threads: 1
    resources:
        mem_mb=4000,
        runtime=10,
    params:
        config=PLAN.params("setup", "render"),
        version=code_version("stepedge.pipeline.reflector"),
    script:
        "../../scripts/reflector_response.py"


# results/dictionary/setup.json, the setup digest the shards are rendered for, is written by the
# scheduling process (stepedge.pipeline.preflight.check_dictionary_setup): anew, newer than every shard,
# when a shard records another setup, so that every shard is rendered again.
rule render_shard:
    input:
        calibration=PLAN.dictionary_calibration,
        reflector=PLAN.dictionary_reflector,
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
        reflector=PLAN.dictionary_reflector,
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
