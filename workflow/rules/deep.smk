# The deep branch (vprscale.deep): SPED-style curation of webcam archives and formula-driven
# pre-training data; models (published weights, seeded initial weights for the random-init
# controls and copied layers, place-classification training); per-layer features of every
# traverse.


def webcam_manifest(wildcards):
    """The generated archive's manifest, or none for a root: folder (fingerprinted instead)."""
    w = PLAN.webcams[wildcards.archive]
    return [] if w["root"] else f"resources/webcams/{wildcards.archive}/manifest.json"


def model_init_inputs(wildcards):
    """What a model's initial weights are read from: a caffemodel, another model, or nothing."""
    return PLAN.model_init_inputs(wildcards.model)


def train_inputs(wildcards):
    spec = PLAN.models[wildcards.model]
    holdout = PLAN.holdout_file(spec.train_on)
    return {
        "store": PLAN.store_file(spec.train_on),
        **({"holdout": holdout} if holdout else {}),
        **model_init_inputs(wildcards),
    }


def scaling_inputs(wildcards):
    points = list(PLAN.scaling)
    inputs = {
        "places": [f"results/models/{m}/places.csv" for m in points],
        "histories": [f"results/models/{m}/history.csv" for m in points],
        "stores": [PLAN.store_file(PLAN.models[m].train_on) for m in points],
    }
    if PLAN.cnn_models:
        inputs["table"] = "results/tables/auc.csv"
    return inputs


rule curate_all:
    input:
        PLAN.curated_targets(),


rule train_all:
    input:
        PLAN.model_targets(),


rule extract_all:
    input:
        PLAN.feature_targets(),


# A webcam archive (one folder per camera) -> a curated store: manifest, removal report, images
# resized once to the training size. A root: archive is tracked by a fingerprint of its files.
rule curate:
    input:
        manifest=webcam_manifest,
    output:
        "results/curated/{archive}/store.json",
    log:
        "results/logs/curate/{archive}.log",
    benchmark:
        "results/benchmarks/curate/{archive}.tsv"
    threads: 2
    resources:
        mem_mb=job_mem_mb("curate"),
    params:
        conf=stage_conf("curate"),
    run:
        run_stage("vprscale.deep.curate.curate", input, output, params, log, threads)


# The scaling study's stores: a curated store restricted to a seeded, nested subset of its
# cameras (images hard-linked), one per scaling.cameras count.
rule subset_store:
    input:
        store=lambda w: PLAN.store_file(PLAN.subsets[w.subset]["archive"]),
    output:
        "results/curated/{subset}/store.json",
    log:
        "results/logs/subset_store/{subset}.log",
    wildcard_constraints:
        subset=alternatives(PLAN.subsets),
    params:
        conf=stage_conf("subset_store"),
    run:
        run_stage(
            "vprscale.deep.scaling.subset_store",
            input,
            output,
            params,
            log,
            threads,
        )


# The scaling study's table and figure: held-out places and benchmark auc against the number
# of training cameras, at one recipe and budget.
rule scaling_table:
    input:
        unpack(scaling_inputs),
    output:
        csv="results/tables/scaling.csv",
        md=report(
            "results/tables/scaling.md",
            caption="../report/scaling.rst",
            category="Scaling study",
            labels={"format": "Markdown"},
        ),
        figure=report(
            "results/figures/scaling.png",
            caption="../report/scaling.rst",
            category="Scaling study",
            labels={"format": "figure"},
        ),
    log:
        "results/logs/scaling_table.log",
    params:
        conf=stage_conf("scaling_table"),
    run:
        run_stage(
            "vprscale.deep.scaling.scaling_table",
            input,
            output,
            params,
            log,
            threads,
        )


# FractalDB-style classes of iterated-function-system fractals, written as a curated store.
rule generate_fractals:
    output:
        "resources/fractals/{fractal}/store.json",
    log:
        "results/logs/generate_fractals/{fractal}.log",
    benchmark:
        "results/benchmarks/generate_fractals/{fractal}.tsv"
    threads: 2
    params:
        conf=stage_conf("generate_fractals"),
    script:
        "../scripts/generate_fractals.py"


rule download_weights:
    output:
        "resources/weights/{weightfile}.caffemodel",
    log:
        "results/logs/download_weights/{weightfile}.log",
    params:
        conf=stage_conf("download_weights"),
    script:
        "../scripts/download_weights.py"


rule init_model:
    input:
        unpack(model_init_inputs),
    output:
        "results/models/{model}/model.pt",
    log:
        "results/logs/init_model/{model}.log",
    wildcard_constraints:
        model=alternatives(m for m, spec in PLAN.models.items() if not spec.trained),
    resources:
        mem_mb=job_mem_mb("init_model"),
    params:
        conf=stage_conf("init_model"),
    script:
        "../scripts/init_model.py"


# Checkpoints (results/models/{model}/checkpoint.pt) and best.pt are not outputs: a killed job
# resumes from the last checkpoint when rerun; both are removed once model.pt is written.
rule train_model:
    input:
        unpack(train_inputs),
    output:
        model="results/models/{model}/model.pt",
        history="results/models/{model}/history.csv",
        places="results/models/{model}/places.csv",
        curves=report(
            "results/models/{model}/curves.png",
            caption="../report/curves.rst",
            category="Networks · filters, patches, training",
            subcategory="{model}",
            labels={"model": "{model}", "figure": "training curves"},
        ),
    log:
        "results/logs/train_model/{model}.log",
    benchmark:
        "results/benchmarks/train_model/{model}.tsv"
    wildcard_constraints:
        model=alternatives(m for m, spec in PLAN.models.items() if spec.trained),
    threads: 2
    resources:
        mem_mb=job_mem_mb("train_model"),
        gpu=1,
    params:
        conf=stage_conf("train_model"),
    script:
        "../scripts/train_model.py"


# Every configured layer of a model for the frames of one traverse, from one forward pass per
# batch: the feature cache that the cnn method and every encoder read.
rule extract_features:
    input:
        model="results/models/{model}/model.pt",
        index="results/index/{dataset}/{traverse}.json",
    output:
        "results/features/{dataset}/{traverse}/{model}.h5",
    log:
        "results/logs/extract_features/{dataset}/{traverse}/{model}.log",
    benchmark:
        "results/benchmarks/extract_features/{dataset}/{traverse}/{model}.tsv"
    threads: 2
    resources:
        mem_mb=job_mem_mb("extract_features"),
    params:
        conf=stage_conf("extract_features"),
    run:
        run_stage(
            "vprscale.deep.extract.extract_features",
            input,
            output,
            params,
            log,
            threads,
        )
