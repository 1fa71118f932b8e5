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
