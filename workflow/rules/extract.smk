# Per-layer CNN features of every traverse, and the cnn method: a layer's flattened activations
# (encoder "none") compared across a pair; evaluate.smk evaluates it like every other method.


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
    params:
        extract=extract_params,
    script:
        "../scripts/extract_features.py"


# One job per (pair, model) matches all its layers (one match file per layer), so that the many
# small matches cost one Python start each pair and model; models with the same layers share a
# rule (CNN_GROUPS, e.g. match_cnn_amosnet_hybridnet and match_cnn_caffenet).
for group, (layers, models) in CNN_GROUPS.items():

    rule:
        name:
            f"match_cnn_{group}"
        input:
            query="results/features/{dataset}/{query}/{model}.h5",
            reference="results/features/{dataset}/{reference}/{model}.h5",
        output:
            expand(
                "results/matches/{{dataset}}/{{reference}}/{{query}}/cnn/{{model}}/{layer}/none.npz",
                layer=layers,
            ),
        log:
            "results/logs/match_cnn/{dataset}/{reference}/{query}/{model}.log",
        wildcard_constraints:
            model=_alternatives(models),
        threads: 2
        params:
            layers=list(layers),
            metric=config["cnn"]["metric"],
            matching=config["matching"],
        script:
            "../scripts/match_cnn.py"
