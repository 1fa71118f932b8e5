# Models: published weights (downloaded), seeded initial weights (the random-init controls, and
# layers copied from another model), and place-classification training on a curated store.


rule download_weights:
    output:
        "resources/weights/{weightfile}.caffemodel",
    log:
        "results/logs/download_weights/{weightfile}.log",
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
        model=UNTRAINED_MODELS,
    params:
        model=model_params,
    script:
        "../scripts/init_model.py"


# Checkpoints (results/models/{model}/checkpoint.pt) are not outputs: a killed job resumes from
# the last one when rerun.
rule train_model:
    input:
        unpack(train_inputs),
    output:
        model="results/models/{model}/model.pt",
        history="results/models/{model}/history.csv",
        curves=report(
            "results/models/{model}/curves.png",
            caption="../report/curves.rst",
            category="Training",
            labels={"model": "{model}"},
        ),
    log:
        "results/logs/train_model/{model}.log",
    benchmark:
        "results/benchmarks/train_model/{model}.tsv"
    wildcard_constraints:
        model=TRAINED_MODELS,
    threads: 2
    params:
        model=model_params,
        train=train_params,
    script:
        "../scripts/train_model.py"
