# SIFT bag-of-words (vprscale.baselines.bow), the paper's FAB-MAP-style baseline: methods bow (tf-idf
# cosine) and bow_verified (the bow candidates re-ranked by RANSAC inliers). The vocabulary and
# the idf come from the pair's reference traverse only, never from a query.


rule sift_features:
    input:
        index="results/index/{dataset}/{traverse}.json",
    output:
        "results/baselines/{dataset}/{traverse}/sift.h5",
    log:
        "results/logs/sift_features/{dataset}/{traverse}.log",
    benchmark:
        "results/benchmarks/sift_features/{dataset}/{traverse}.tsv"
    threads: 2
    params:
        conf=bow_extract_params,
    script:
        "../scripts/sift_features.py"


rule bow_vocabulary:
    input:
        "results/baselines/{dataset}/{reference}/sift.h5",
    output:
        "results/baselines/{dataset}/{reference}/bow_vocabulary/{size}.npz",
    log:
        "results/logs/bow_vocabulary/{dataset}/{reference}/{size}.log",
    benchmark:
        "results/benchmarks/bow_vocabulary/{dataset}/{reference}/{size}.tsv"
    wildcard_constraints:
        size=r"\d+",
    threads: 2
    params:
        conf=bow_vocabulary_params,
    script:
        "../scripts/bow_vocabulary.py"


rule bow_encode:
    input:
        unpack(bow_encode_inputs),
    output:
        "results/baselines/{dataset}/{traverse}/bow/{reference}.npz",
    log:
        "results/logs/bow_encode/{dataset}/{traverse}/{reference}.log",
    threads: 1
    script:
        "../scripts/bow_encode.py"


rule match_bow:
    input:
        query="results/baselines/{dataset}/{query}/bow/{reference}.npz",
        reference="results/baselines/{dataset}/{reference}/bow/{reference}.npz",
    output:
        "results/matches/{dataset}/{reference}/{query}/bow.npz",
    log:
        "results/logs/match_bow/{dataset}/{reference}/{query}.log",
    params:
        matching=config["matching"],
    script:
        "../scripts/match_bow.py"


rule verify_bow:
    input:
        matches="results/matches/{dataset}/{reference}/{query}/bow.npz",
        query="results/baselines/{dataset}/{query}/sift.h5",
        reference="results/baselines/{dataset}/{reference}/sift.h5",
    output:
        "results/matches/{dataset}/{reference}/{query}/bow_verified.npz",
    log:
        "results/logs/verify_bow/{dataset}/{reference}/{query}.log",
    benchmark:
        "results/benchmarks/verify_bow/{dataset}/{reference}/{query}.tsv"
    threads: 2
    params:
        conf=bow_verify_params,
    script:
        "../scripts/verify_bow.py"
