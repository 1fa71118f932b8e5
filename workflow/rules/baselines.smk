# Classical baselines: single-image SAD and SeqSLAM over one shared difference matrix.


rule seqslam_preprocess:
    input:
        index="results/index/{dataset}/{traverse}.json",
    output:
        "results/baselines/{dataset}/{traverse}/seqslam_input.npy",
    log:
        "results/logs/seqslam_preprocess/{dataset}/{traverse}.log",
    benchmark:
        "results/benchmarks/seqslam_preprocess/{dataset}/{traverse}.tsv"
    threads: 2
    params:
        conf=preprocess_params,
    script:
        "../scripts/seqslam_preprocess.py"


rule sad_difference:
    input:
        query="results/baselines/{dataset}/{query}/seqslam_input.npy",
        reference="results/baselines/{dataset}/{reference}/seqslam_input.npy",
    output:
        "results/baselines/{dataset}/{reference}/{query}/sad_difference.npy",
    log:
        "results/logs/sad_difference/{dataset}/{reference}/{query}.log",
    benchmark:
        "results/benchmarks/sad_difference/{dataset}/{reference}/{query}.tsv"
    threads: 4
    script:
        "../scripts/sad_difference.py"


rule match_sad:
    input:
        unpack(sad_inputs),
    output:
        "results/matches/{dataset}/{reference}/{query}/sad.npz",
    log:
        "results/logs/match_sad/{dataset}/{reference}/{query}.log",
    threads: 4
    params:
        mode=config["matching"],
    script:
        "../scripts/match_sad.py"


rule match_seqslam:
    input:
        "results/baselines/{dataset}/{reference}/{query}/sad_difference.npy",
    output:
        "results/matches/{dataset}/{reference}/{query}/seqslam.npz",
    log:
        "results/logs/match_seqslam/{dataset}/{reference}/{query}.log",
    benchmark:
        "results/benchmarks/match_seqslam/{dataset}/{reference}/{query}.tsv"
    threads: 2
    params:
        conf=config["seqslam"],
    script:
        "../scripts/match_seqslam.py"
