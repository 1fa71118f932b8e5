# Classical baselines: SeqSLAM exactly as OpenSeqSLAM (seqslam: its own uint8 preprocessing and
# difference matrix), and vprscale's improved SeqSLAM (seqslam_improved) and single-image SAD over
# one shared difference matrix of float z-scores (vprscale.baselines.stages).


rule openseqslam_preprocess:
    input:
        index="results/index/{dataset}/{traverse}.json",
    output:
        "results/baselines/{dataset}/{traverse}/openseqslam_input.npy",
    log:
        "results/logs/openseqslam_preprocess/{dataset}/{traverse}.log",
    benchmark:
        "results/benchmarks/openseqslam_preprocess/{dataset}/{traverse}.tsv"
    threads: 2
    params:
        conf=preprocess_params,
    script:
        "../scripts/openseqslam_preprocess.py"


rule openseqslam_difference:
    input:
        query="results/baselines/{dataset}/{query}/openseqslam_input.npy",
        reference="results/baselines/{dataset}/{reference}/openseqslam_input.npy",
    output:
        "results/baselines/{dataset}/{reference}/{query}/openseqslam_difference.npy",
    log:
        "results/logs/openseqslam_difference/{dataset}/{reference}/{query}.log",
    benchmark:
        "results/benchmarks/openseqslam_difference/{dataset}/{reference}/{query}.tsv"
    threads: 2
    script:
        "../scripts/openseqslam_difference.py"


rule match_seqslam:
    input:
        "results/baselines/{dataset}/{reference}/{query}/openseqslam_difference.npy",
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


rule match_seqslam_improved:
    input:
        "results/baselines/{dataset}/{reference}/{query}/sad_difference.npy",
    output:
        "results/matches/{dataset}/{reference}/{query}/seqslam_improved.npz",
    log:
        "results/logs/match_seqslam_improved/{dataset}/{reference}/{query}.log",
    benchmark:
        "results/benchmarks/match_seqslam_improved/{dataset}/{reference}/{query}.tsv"
    threads: 2
    params:
        conf=config["seqslam"],
    script:
        "../scripts/match_seqslam_improved.py"
