# Classical baselines (vprscale.baselines): SeqSLAM exactly as OpenSeqSLAM (seqslam: its own
# uint8 preprocessing and difference matrix), vprscale's improved SeqSLAM (seqslam_improved) and
# single-image SAD over one shared difference matrix of float z-scores, and the SIFT bag-of-words
# (bow: tf-idf cosine; bow_verified: its candidates re-ranked by RANSAC inliers), the paper's
# FAB-MAP-style baseline. The vocabulary and the idf come from the pair's reference traverse only.


def sad_inputs(wildcards):
    base = f"results/baselines/{wildcards.dataset}"
    if PLAN.config["matching"]["mode"] == "topk":
        return {
            "query": f"{base}/{wildcards.query}/seqslam_input.npy",
            "reference": f"{base}/{wildcards.reference}/seqslam_input.npy",
        }
    return {
        "difference": f"{base}/{wildcards.reference}/{wildcards.query}/sad_difference.npy"
    }


def bow_encode_inputs(wildcards):
    """A traverse's SIFT file and its reference's vocabulary; a query also reads the reference's
    BoW file for its idf (fitted on the reference only)."""
    w = wildcards
    base = f"results/baselines/{w.dataset}"
    inputs = {
        "sift": f"{base}/{w.traverse}/sift.h5",
        "vocabulary": f"{base}/{w.reference}/bow_vocabulary/{PLAN.bow['vocabulary_size']}.npz",
    }
    if w.traverse != w.reference:
        inputs["idf"] = f"{base}/{w.reference}/bow/{w.reference}.npz"
    return inputs


# every match file of every pair (all methods, cnn and cnn+seq included)
rule baselines_all:
    input:
        PLAN.match_targets(),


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
        conf=stage_conf("openseqslam_preprocess"),
    run:
        run_stage(
            "vprscale.baselines.openseqslam.openseqslam_preprocess",
            input,
            output,
            params,
            log,
            threads,
        )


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
    resources:
        mem_mb=job_mem_mb("openseqslam_difference"),
    params:
        conf=stage_conf("openseqslam_difference"),
    run:
        run_stage(
            "vprscale.baselines.openseqslam.openseqslam_difference",
            input,
            output,
            params,
            log,
            threads,
        )


rule match_seqslam:
    input:
        difference="results/baselines/{dataset}/{reference}/{query}/openseqslam_difference.npy",
    output:
        "results/matches/{dataset}/{reference}/{query}/seqslam.npz",
    log:
        "results/logs/match_seqslam/{dataset}/{reference}/{query}.log",
    benchmark:
        "results/benchmarks/match_seqslam/{dataset}/{reference}/{query}.tsv"
    threads: 2
    resources:
        mem_mb=job_mem_mb("match_seqslam"),
    params:
        conf=stage_conf("match_seqslam"),
    run:
        run_stage(
            "vprscale.baselines.openseqslam.match_seqslam",
            input,
            output,
            params,
            log,
            threads,
        )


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
        conf=stage_conf("seqslam_preprocess"),
    run:
        run_stage(
            "vprscale.baselines.sad.seqslam_preprocess",
            input,
            output,
            params,
            log,
            threads,
        )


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
    resources:
        mem_mb=job_mem_mb("sad_difference"),
    params:
        conf=stage_conf("sad_difference"),
    run:
        run_stage(
            "vprscale.baselines.sad.sad_difference",
            input,
            output,
            params,
            log,
            threads,
        )


rule match_sad:
    input:
        unpack(sad_inputs),
    output:
        "results/matches/{dataset}/{reference}/{query}/sad.npz",
    log:
        "results/logs/match_sad/{dataset}/{reference}/{query}.log",
    threads: 4
    resources:
        mem_mb=job_mem_mb("match_sad"),
    params:
        conf=stage_conf("match_sad"),
    run:
        run_stage(
            "vprscale.baselines.sad.match_sad", input, output, params, log, threads
        )


rule match_seqslam_improved:
    input:
        difference="results/baselines/{dataset}/{reference}/{query}/sad_difference.npy",
    output:
        "results/matches/{dataset}/{reference}/{query}/seqslam_improved.npz",
    log:
        "results/logs/match_seqslam_improved/{dataset}/{reference}/{query}.log",
    benchmark:
        "results/benchmarks/match_seqslam_improved/{dataset}/{reference}/{query}.tsv"
    threads: 2
    resources:
        mem_mb=job_mem_mb("match_seqslam_improved"),
    params:
        conf=stage_conf("match_seqslam_improved"),
    run:
        run_stage(
            "vprscale.baselines.seqslam.match_seqslam_improved",
            input,
            output,
            params,
            log,
            threads,
        )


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
        conf=stage_conf("sift_features"),
    run:
        run_stage(
            "vprscale.baselines.bow.sift.sift_features",
            input,
            output,
            params,
            log,
            threads,
        )


rule bow_vocabulary:
    input:
        sift="results/baselines/{dataset}/{reference}/sift.h5",
    output:
        "results/baselines/{dataset}/{reference}/bow_vocabulary/{size}.npz",
    log:
        "results/logs/bow_vocabulary/{dataset}/{reference}/{size}.log",
    benchmark:
        "results/benchmarks/bow_vocabulary/{dataset}/{reference}/{size}.tsv"
    wildcard_constraints:
        size=r"\d+",
    threads: 2
    resources:
        mem_mb=job_mem_mb("bow_vocabulary"),
    params:
        conf=stage_conf("bow_vocabulary"),
    run:
        run_stage(
            "vprscale.baselines.bow.vocabulary.bow_vocabulary",
            input,
            output,
            params,
            log,
            threads,
        )


rule bow_encode:
    input:
        unpack(bow_encode_inputs),
    output:
        "results/baselines/{dataset}/{traverse}/bow/{reference}.npz",
    log:
        "results/logs/bow_encode/{dataset}/{traverse}/{reference}.log",
    threads: 1
    resources:
        mem_mb=job_mem_mb("bow_encode"),
    params:
        conf=stage_conf("bow_encode"),
    run:
        run_stage(
            "vprscale.baselines.bow.tfidf.bow_encode",
            input,
            output,
            params,
            log,
            threads,
        )


rule match_bow:
    input:
        query="results/baselines/{dataset}/{query}/bow/{reference}.npz",
        reference="results/baselines/{dataset}/{reference}/bow/{reference}.npz",
    output:
        "results/matches/{dataset}/{reference}/{query}/bow.npz",
    log:
        "results/logs/match_bow/{dataset}/{reference}/{query}.log",
    resources:
        mem_mb=job_mem_mb("match_bow"),
    params:
        conf=stage_conf("match_bow"),
    run:
        run_stage(
            "vprscale.baselines.bow.tfidf.match_bow",
            input,
            output,
            params,
            log,
            threads,
        )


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
    resources:
        mem_mb=job_mem_mb("verify_bow"),
    params:
        conf=stage_conf("verify_bow"),
    script:
        "../scripts/verify_bow.py"
