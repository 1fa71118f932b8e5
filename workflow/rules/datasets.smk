# Inputs that the workflow makes itself: the synthetic benchmark and webcam archive (offline), and
# explicit, checksummed downloads of the real benchmarks. Each writes manifest.json last, so a
# half-written dataset is never taken as complete. Then the data layer every method reads: one
# index (image list) per traverse and one checked ground truth per pair.


rule generate_route_benchmark:
    output:
        "resources/datasets/{dataset}/manifest.json",
    log:
        "results/logs/generate_route_benchmark/{dataset}.log",
    benchmark:
        "results/benchmarks/generate_route_benchmark/{dataset}.tsv"
    wildcard_constraints:
        dataset=GENERATED_DATASETS,
    params:
        conf=generator_params,
    script:
        "../scripts/generate_routes.py"


rule download_dataset:
    output:
        "resources/datasets/{dataset}/manifest.json",
    log:
        "results/logs/download_dataset/{dataset}.log",
    wildcard_constraints:
        dataset=DOWNLOADED_DATASETS,
    params:
        dataset=dataset_params,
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
        archive=GENERATED_WEBCAMS,
    params:
        conf=webcam_generator_params,
    script:
        "../scripts/generate_webcams.py"


# The one list of a traverse's frames. For a root: folder the params carry the fingerprint of its
# files (names, sizes, mtimes) computed when the DAG is built, so an edited, added or removed
# image reruns this job and what depends on it (Snakemake's params rerun trigger); generated and
# downloaded datasets are tracked through their manifest.json.
rule index_traverse:
    input:
        dataset_manifest,
    output:
        "results/index/{dataset}/{traverse}.json",
    log:
        "results/logs/index_traverse/{dataset}/{traverse}.log",
    params:
        traverse=traverse_params,
        fingerprint=traverse_fingerprint,
    script:
        "../scripts/index_traverse.py"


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
        ground_truth=gt_params,
        fingerprint=ground_truth_fingerprint,
    script:
        "../scripts/ground_truth.py"
