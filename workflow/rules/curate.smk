# Training data: SPED-style curation of webcam archives, and formula-driven pre-training data.


# A webcam archive (one folder per camera) -> a curated store: manifest, removal report, images
# resized once to the training size. A root: archive is tracked by a fingerprint of its files.
rule curate:
    input:
        webcam_manifest,
    output:
        "results/curated/{archive}/store.json",
    log:
        "results/logs/curate/{archive}.log",
    benchmark:
        "results/benchmarks/curate/{archive}.tsv"
    threads: 2
    params:
        conf=config["curate"],
        root=webcam_dir,
        fingerprint=webcam_fingerprint,
    script:
        "../scripts/curate.py"


# FractalDB-style classes of iterated-function-system fractals, written as a curated store.
rule generate_fractals:
    output:
        "resources/fractals/{fractal}/store.json",
    log:
        "results/logs/generate_fractals/{fractal}.log",
    benchmark:
        "results/benchmarks/generate_fractals/{fractal}.tsv"
    threads: 2
    params:
        conf=fractal_params,
    script:
        "../scripts/generate_fractals.py"
