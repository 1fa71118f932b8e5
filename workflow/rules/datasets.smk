# Inputs that the workflow makes itself: the synthetic benchmark and webcam archive (offline), and
# explicit, checksummed downloads of the real benchmarks. Each writes manifest.json last, so a
# half-written dataset is never taken as complete. Then the data layer every method reads: one
# index (image list) per traverse and one checked ground truth per pair (vprscale.datasets).


def dataset_manifest(wildcards):
    """The file that says a dataset is on disk: generated/downloaded manifest, or none for root."""
    return PLAN.dataset_manifest(wildcards.dataset) or []


def ground_truth_inputs(wildcards):
    """The pair's two indexes, and its ground-truth files (root: folders) or the manifest."""
    w = wildcards
    inputs = {
        "reference": f"results/index/{w.dataset}/{w.reference}.json",
        "query": f"results/index/{w.dataset}/{w.query}.json",
    }
    files = PLAN.inputs.pair_files(w.dataset, w.reference, w.query)
    if files:
        inputs["files"] = files
    return inputs


rule datasets_all:
    input:
        PLAN.dataset_targets(),


rule generate_route_benchmark:
    output:
        "resources/datasets/{dataset}/manifest.json",
    log:
        "results/logs/generate_route_benchmark/{dataset}.log",
    benchmark:
        "results/benchmarks/generate_route_benchmark/{dataset}.tsv"
    wildcard_constraints:
        dataset=alternatives(PLAN.generated_datasets()),
    threads: workflow.cores
    params:
        conf=stage_conf("generate_route_benchmark"),
    script:
        "../scripts/generate_route_benchmark.py"


rule download_dataset:
    output:
        "resources/datasets/{dataset}/manifest.json",
    log:
        "results/logs/download_dataset/{dataset}.log",
    wildcard_constraints:
        dataset=alternatives(PLAN.downloaded_datasets()),
    params:
        conf=stage_conf("download_dataset"),
    script:
        "../scripts/download_dataset.py"


rule generate_webcams:
    output:
        "resources/webcams/{archive}/manifest.json",
    log:
        "results/logs/generate_webcams/{archive}.log",
    benchmark:
        "results/benchmarks/generate_webcams/{archive}.tsv"
    wildcard_constraints:
        archive=alternatives(PLAN.generated_webcams()),
    threads: workflow.cores
    params:
        conf=stage_conf("generate_webcams"),
    script:
        "../scripts/generate_webcams.py"


# The one list of a traverse's frames. For a root: folder the conf carries the fingerprint of its
# files (names, sizes, mtimes) computed when the DAG is built, so an edited, added or removed
# image reruns this job and what depends on it (Snakemake's params rerun trigger); generated and
# downloaded datasets are tracked through their manifest.json.
rule index_traverse:
    input:
        manifest=dataset_manifest,
    output:
        "results/index/{dataset}/{traverse}.json",
    log:
        "results/logs/index_traverse/{dataset}/{traverse}.log",
    params:
        conf=stage_conf("index_traverse"),
    run:
        run_stage(
            "vprscale.datasets.stages.index_traverse",
            input,
            output,
            params,
            log,
            threads,
        )


# Ground truth of a pair over the frames of its two indexes: alignment and counts checked, the
# correspondence or positions files as inputs (and fingerprinted, for root: folders).
rule ground_truth:
    input:
        unpack(ground_truth_inputs),
    output:
        "results/groundtruth/{dataset}/{reference}/{query}.npz",
    log:
        "results/logs/ground_truth/{dataset}/{reference}/{query}.log",
    params:
        conf=stage_conf("ground_truth"),
    run:
        run_stage(
            "vprscale.datasets.stages.ground_truth",
            input,
            output,
            params,
            log,
            threads,
        )
