# Ground truth + matches -> metrics per (dataset, reference, query, method); tables: report.smk.


rule evaluate:
    input:
        matches="results/matches/{dataset}/{reference}/{query}/{method}.npz",
        ground_truth="results/groundtruth/{dataset}/{reference}/{query}.npz",
    output:
        "results/evaluation/{dataset}/{reference}/{query}/{method}.json",
    log:
        "results/logs/evaluate/{dataset}/{reference}/{query}/{method}.log",
    params:
        evaluation=config["evaluation"],
    script:
        "../scripts/evaluate.py"


# cnn matches: the same evaluation, one job per (pair, model) over its layers, with the model's
# network, layer, encoder and weights labels.
for group, (layers, models) in CNN_GROUPS.items():

    rule:
        name:
            f"evaluate_cnn_{group}"
        input:
            matches=expand(
                "results/matches/{{dataset}}/{{reference}}/{{query}}/cnn/{{model}}/{layer}/none.npz",
                layer=layers,
            ),
            ground_truth="results/groundtruth/{dataset}/{reference}/{query}.npz",
        output:
            expand(
                "results/evaluation/{{dataset}}/{{reference}}/{{query}}/cnn/{{model}}/{layer}/none.json",
                layer=layers,
            ),
        log:
            "results/logs/evaluate/{dataset}/{reference}/{query}/cnn/{model}.log",
        wildcard_constraints:
            model=_alternatives(models),
        params:
            layers=list(layers),
            evaluation=config["evaluation"],
            labels=cnn_labels,
        script:
            "../scripts/evaluate_cnn.py"
