# Helper functions of the workflow: config validation, wildcard constraints, target lists and
# input functions. Rule files hold rules only.
import re
import sys
from pathlib import Path

from snakemake.exceptions import WorkflowError
from snakemake.utils import min_version

min_version("8.0")

try:
    import vprscale  # noqa: F401
except ImportError:
    raise WorkflowError(
        f"the vprscale package is not installed in this Python ({sys.executable}): run `make venv` "
        "and use .venv/bin/snakemake, or `pip install -r environment.txt && pip install --no-deps "
        "-e .` in your own environment"
    ) from None

from vprscale.config import (
    ConfigError,
    reparse_config_overrides,
    validate_config,
)  # noqa: E402
from vprscale.datasets import (
    dataset_pairs,
    dataset_root,
    dataset_spec,
    traverse_specs,
)  # noqa: E402
from vprscale.datasets.loader import ground_truth_conf  # noqa: E402

from vprscale.baselines.bow import EXTRACT_KEYS as BOW_EXTRACT_KEYS, merge_bow_conf  # noqa: E402
from vprscale.datasets.tracking import check_inputs  # noqa: E402
from vprscale.encoders.encode import cnn_rows, encoder_specs  # noqa: E402
from vprscale.match.sequence import sequence_conf, sequence_runs  # noqa: E402
from vprscale.deep.models import (
    WEIGHT_FILES,
    caffemodel_path,
    check_models,
    cnn_layers,
    cnn_models,
    model_specs,
    weights_label,
)  # noqa: E402

# --config values arrive as strings from Snakemake's parser: give them their YAML types, then
# validate (schema + semantics) and check every local input, all before the first job.
reparse_config_overrides(config, workflow.config_settings.config_args)
try:
    validate_config(config, Path(workflow.basedir) / "schemas" / "config.schema.yaml")
    check_models(config)
    INPUTS = check_inputs(config)
    ENCODER_SPECS = encoder_specs(config)
    BOW = merge_bow_conf(config.get("bow"))
    SEQUENCE_RUNS = sequence_runs(config, ENCODER_SPECS)
except (ConfigError, ValueError) as err:
    raise WorkflowError(str(err)) from None

DATASETS = config["datasets"]
WEBCAMS = config["webcams"]
METHODS = config["methods"]
# methods with one match file per pair ({method}.npz); cnn has one per model x layer x encoder
PIXEL_METHODS = [m for m in METHODS if m != "cnn"]
MODELS = model_specs(config)
FRACTALS = config["fractals"]
CNN_MODELS = cnn_models(config) if "cnn" in METHODS else []
# encoder "none" is a layer's flattened activations; the others are config encoders: (vprscale.encoders.encode)
ENCODERS = ["none", *ENCODER_SPECS]


# (layer label, encoder) of every cnn row of each model: its layers, then each encoder's; resolved
# once here, since the targets and every cnn job's input functions read them
MODEL_ROWS = {m: cnn_rows(config, m, ENCODER_SPECS) for m in CNN_MODELS}


def model_rows(model):
    return MODEL_ROWS[model]


def _cnn_groups():
    """Models grouped by their cnn rows: rule suffix -> (rows, models). One match job and one
    evaluation job per (pair, model) cover all its rows."""
    by_rows = {}
    for m in CNN_MODELS:
        by_rows.setdefault(tuple(model_rows(m)), []).append(m)
    groups = {}
    for rows, models in by_rows.items():
        networks = sorted({MODELS[m].network for m in models})
        groups["_".join(networks)] = (rows, models)
    if len(groups) != len(by_rows):  # two row sets over the same networks: number them
        groups = {str(i): v for i, v in enumerate(by_rows.items())}
    return groups


CNN_GROUPS = _cnn_groups()
NEVER = "(?!x)x"  # a regex that matches nothing


def _alternatives(names):
    names = sorted(set(names))
    return "|".join(re.escape(n) for n in names) if names else NEVER


def _generated():
    return [
        n
        for n, d in DATASETS.items()
        if d["kind"] == "synthetic_route" and not d["root"]
    ]


def _downloaded():
    return [
        n
        for n, d in DATASETS.items()
        if not d["root"]
        and d["kind"] != "synthetic_route"
        and dataset_spec(d["kind"]).downloads
    ]


GENERATED_DATASETS = _alternatives(_generated())
DOWNLOADED_DATASETS = _alternatives(_downloaded())
GENERATED_WEBCAMS = _alternatives(
    n for n, w in WEBCAMS.items() if w["kind"] == "synthetic_webcams" and not w["root"]
)
TRAINED_MODELS = _alternatives(m for m, spec in MODELS.items() if spec.trained)
UNTRAINED_MODELS = _alternatives(m for m, spec in MODELS.items() if not spec.trained)
PAIRS = [
    (d, ref, query)
    for d, dconf in DATASETS.items()
    for ref, query in dataset_pairs(dconf)
]


wildcard_constraints:
    dataset=_alternatives(DATASETS),
    traverse=_alternatives(t for d in DATASETS.values() for t in traverse_specs(d)),
    reference=_alternatives(ref for _, ref, _ in PAIRS),
    query=_alternatives(query for _, _, query in PAIRS),
    method=_alternatives(PIXEL_METHODS),
    archive=_alternatives(WEBCAMS),
    fractal=_alternatives(FRACTALS),
    model=_alternatives(MODELS),
    layer=_alternatives(label for m in CNN_MODELS for label, _ in model_rows(m)),
    encoder=_alternatives(ENCODERS),
    weightfile=_alternatives(WEIGHT_FILES),


# ---- input functions ---------------------------------------------------------------------------
def dataset_manifest(wildcards):
    """The file that says a dataset is on disk: generated/downloaded manifest, or none for root."""
    name = wildcards.dataset
    if DATASETS[name]["root"]:
        return []
    return str(dataset_root(name, DATASETS[name]) / "manifest.json")


def ground_truth_inputs(wildcards):
    """The pair's two indexes, and its ground-truth files (root: folders) or the manifest."""
    w = wildcards
    inputs = {
        "reference": f"results/index/{w.dataset}/{w.reference}.json",
        "query": f"results/index/{w.dataset}/{w.query}.json",
    }
    files = INPUTS.pair_files(w.dataset, w.reference, w.query)
    if files:
        inputs["files"] = files
    return inputs


def webcam_manifest(wildcards):
    """The generated archive's manifest, or none for a root: folder (fingerprinted instead)."""
    w = WEBCAMS[wildcards.archive]
    return [] if w["root"] else f"resources/webcams/{wildcards.archive}/manifest.json"


def webcam_dir(wildcards):
    w = WEBCAMS[wildcards.archive]
    return w["root"] or f"resources/webcams/{wildcards.archive}"


def store_file(name):
    """The curated store a model trains on: a curated webcam archive or a fractal store."""
    if name in FRACTALS:
        return f"resources/fractals/{name}/store.json"
    return f"results/curated/{name}/store.json"


def model_init_inputs(wildcards):
    """What a model's initial weights are read from: a caffemodel, another model, or nothing."""
    spec = MODELS[wildcards.model]
    if spec.caffemodel:
        return {"caffemodel": str(caffemodel_path(spec.caffemodel))}
    if spec.init_from:
        return {"init": f"results/models/{spec.init_from}/model.pt"}
    return {}


def train_inputs(wildcards):
    spec = MODELS[wildcards.model]
    return {"store": store_file(spec.train_on), **model_init_inputs(wildcards)}


def sad_inputs(wildcards):
    base = f"results/baselines/{wildcards.dataset}"
    if config["matching"]["mode"] == "topk":
        return {
            "query": f"{base}/{wildcards.query}/seqslam_input.npy",
            "reference": f"{base}/{wildcards.reference}/seqslam_input.npy",
        }
    return {
        "difference": f"{base}/{wildcards.reference}/{wildcards.query}/sad_difference.npy"
    }


# ---- params: what each stage depends on (a change reruns that stage and what follows) ------------
def dataset_params(wildcards):
    d = DATASETS[wildcards.dataset]
    return {"kind": d["kind"], "root": d["root"], "traverses": d.get("traverses")}


def traverse_params(wildcards):
    """What a traverse's image list depends on: where it lies and which files are frames."""
    d = DATASETS[wildcards.dataset]
    t = traverse_specs(d)[wildcards.traverse]
    return {"kind": d["kind"], "root": d["root"], "path": t.path, "pattern": t.pattern}


def traverse_fingerprint(wildcards):
    return INPUTS.traverse_fingerprint(wildcards.dataset, wildcards.traverse)


def ground_truth_fingerprint(wildcards):
    w = wildcards
    return INPUTS.pair_fingerprint(w.dataset, w.reference, w.query)


def webcam_fingerprint(wildcards):
    return INPUTS.archive_fingerprint(wildcards.archive)


def model_params(wildcards):
    """What a model's initial weights depend on (the resolved models: entry)."""
    spec = MODELS[wildcards.model]
    return {
        "network": spec.network,
        "seed": spec.seed,
        "input_size": spec.input_size,
        "init": spec.init,
        "num_classes": spec.num_classes,
        "caffemodel": spec.caffemodel,
        "init_from": spec.init_from,
        "init_layers": list(spec.init_layers),
        "weights": weights_label(config, wildcards.model),
    }


def train_params(wildcards):
    return {**config["train"], **config["models"][wildcards.model].get("train", {})}


def fractal_params(wildcards):
    return FRACTALS[wildcards.fractal].get("generate", {})


def extract_params(wildcards):
    c = config["cnn"]
    return {
        "layers": cnn_layers(config, wildcards.model),
        "dtype": c["feature_dtype"],
        "batch_size": c["batch_size"],
        "channels_last": c["channels_last"],
    }


def cnn_labels(wildcards):
    """The table labels of a model's evaluation records, one per cnn row (layer, encoder)."""
    return [
        {
            "network": MODELS[wildcards.model].network,
            "layer": layer,
            "encoder": encoder,
            "weights": weights_label(config, wildcards.model),
        }
        for layer, encoder in model_rows(wildcards.model)
    ]


def descriptor_file(dataset, traverse, model, encoder, reference):
    """What a cnn row of a traverse is matched from: the feature file (encoder none) or the
    encoder's descriptor file (fitted encoders: the one fitted on the pair's reference).
    """
    if encoder == "none":
        return f"results/features/{dataset}/{traverse}/{model}.h5"
    if ENCODER_SPECS[encoder].fitted:
        return (
            f"results/descriptors/{dataset}/{traverse}/{model}/{encoder}/{reference}.h5"
        )
    return f"results/descriptors/{dataset}/{traverse}/{model}/{encoder}.h5"


def cnn_match_inputs(wildcards):
    """query_<encoder> and reference_<encoder> files of every encoder of the model's rows."""
    w = wildcards
    inputs = {}
    for encoder in dict.fromkeys(e for _, e in model_rows(w.model)):
        for side, traverse in (("query", w.query), ("reference", w.reference)):
            inputs[f"{side}_{encoder}"] = descriptor_file(
                w.dataset, traverse, w.model, encoder, w.reference
            )
    return inputs


def cnn_match_rows(wildcards):
    """The match jobs' rows: layer, encoder and the metric it is compared with."""
    return [
        {
            "layer": layer,
            "encoder": encoder,
            "metric": (
                config["cnn"]["metric"]
                if encoder == "none"
                else ENCODER_SPECS[encoder].metric
            ),
        }
        for layer, encoder in model_rows(wildcards.model)
    ]


def encoder_params(name):
    """What an encoder's stages depend on and are given: its resolved conf, the model's labels,
    its plugin file and the chunk size."""
    spec = ENCODER_SPECS[name]
    return lambda wildcards: {
        "conf": spec.conf,
        "labels": spec.layers[wildcards.model],
        "plugin": spec.plugin,
        "chunk_size": config["cnn"]["encode_chunk"],
    }


def plugin_input(name):
    plugin = ENCODER_SPECS[name].plugin
    return [plugin] if plugin else []


def sequence_params(wildcards):
    return sequence_conf(config)


def sequence_labels(wildcards):
    w = wildcards
    return {
        "network": MODELS[w.model].network,
        "layer": w.layer,
        "encoder": w.encoder,
        "weights": weights_label(config, w.model),
    }


def bow_extract_params(wildcards):
    return {k: BOW[k] for k in BOW_EXTRACT_KEYS}


def bow_vocabulary_params(wildcards):
    if int(wildcards.size) != BOW["vocabulary_size"]:
        raise WorkflowError(
            f"bow vocabulary of size {wildcards.size} asked for, but bow.vocabulary_size is "
            f"{BOW['vocabulary_size']}"
        )
    keys = ("vocabulary_size", "max_descriptors", "kmeans_niter", "seed")
    return {k: BOW[k] for k in keys}


def bow_verify_params(wildcards):
    keys = (
        "verify_top_k",
        "ratio",
        "geometry",
        "ransac_threshold",
        "ransac_confidence",
    )
    return {k: BOW[k] for k in (*keys, "ransac_max_iters")}


def bow_encode_inputs(wildcards):
    """A traverse's SIFT file and its reference's vocabulary; a query also reads the reference's
    BoW file for its idf (fitted on the reference only)."""
    w = wildcards
    base = f"results/baselines/{w.dataset}"
    inputs = {
        "sift": f"{base}/{w.traverse}/sift.h5",
        "vocabulary": f"{base}/{w.reference}/bow_vocabulary/{BOW['vocabulary_size']}.npz",
    }
    if w.traverse != w.reference:
        inputs["idf"] = f"{base}/{w.reference}/bow/{w.reference}.npz"
    return inputs


def preprocess_params(wildcards):
    s = config["seqslam"]
    return {"image_size": s["image_size"], "patch_size": s["patch_size"]}


def generator_params(wildcards):
    return DATASETS[wildcards.dataset].get("generate", {})


def webcam_generator_params(wildcards):
    return WEBCAMS[wildcards.archive].get("generate", {})


def gt_params(wildcards):
    return ground_truth_conf(DATASETS[wildcards.dataset])


# ---- targets -----------------------------------------------------------------------------------
def dataset_targets():
    """Datasets on disk, every used traverse's index and every pair's ground truth."""
    out = [
        str(dataset_root(n, DATASETS[n]) / "manifest.json")
        for n in _generated() + _downloaded()
    ]
    out += [
        f"resources/webcams/{n}/manifest.json"
        for n, w in WEBCAMS.items()
        if w["kind"] == "synthetic_webcams" and not w["root"]
    ]
    traverses = dict.fromkeys((d, t) for d, ref, query in PAIRS for t in (ref, query))
    out += [f"results/index/{d}/{t}.json" for d, t in traverses]
    out += [f"results/groundtruth/{d}/{ref}/{query}.npz" for d, ref, query in PAIRS]
    return out


def _pair_outputs(kind, ext, d, ref, query, layers=None):
    """Match or evaluation files of one pair: pixel methods, then cnn model x (layer, encoder)
    (those of ``layers`` only, if given), then the sequence-matched cnn rows (cnn+seq).
    """
    base = f"results/{kind}/{d}/{ref}/{query}"
    out = [f"{base}/{m}.{ext}" for m in PIXEL_METHODS]
    for model in CNN_MODELS:
        for layer, encoder in model_rows(model):
            if layers is None or (layer, encoder) in layers:
                out.append(f"{base}/cnn/{model}/{layer}/{encoder}.{ext}")
    out += [
        f"{base}/cnn+seq/{r['model']}/{r['layer']}/{r['encoder']}.{ext}"
        for r in SEQUENCE_RUNS
    ]
    return out


def match_targets():
    return [f for p in PAIRS for f in _pair_outputs("matches", "npz", *p)]


def evaluation_records():
    return [f for p in PAIRS for f in _pair_outputs("evaluation", "json", *p)]


# the PR figure of a pair shows the pixel methods and every model at this row (layer, encoder)
FIGURE_LAYERS = (("conv5", "none"),)


def pair_records(wildcards):
    w = wildcards
    return _pair_outputs(
        "evaluation", "json", w.dataset, w.reference, w.query, FIGURE_LAYERS
    )


def model_targets():
    """Every model file: the trained networks and their controls."""
    return [f"results/models/{m}/model.pt" for m in MODELS]


def curated_targets():
    stores = {MODELS[m].train_on for m in MODELS if MODELS[m].trained}
    return [store_file(s) for s in sorted(stores)] + [
        f"results/curated/{a}/store.json" for a in WEBCAMS
    ]


def feature_targets():
    traverses = dict.fromkeys((d, t) for d, ref, query in PAIRS for t in (ref, query))
    return [
        f"results/features/{d}/{t}/{m}.h5" for d, t in traverses for m in CNN_MODELS
    ]


def descriptor_targets():
    """Every encoder's descriptor files (and so its fitted states) of every pair."""
    out = []
    for d, ref, query in PAIRS:
        for name, spec in ENCODER_SPECS.items():
            for model in spec.models:
                for traverse in (ref, query):
                    out.append(descriptor_file(d, traverse, model, name, ref))
    return list(dict.fromkeys(out))


def table_targets():
    """auc.csv (all datasets' rows), each dataset's table as CSV, Markdown and HTML, and with
    encoders configured, each dataset's encoder comparison."""
    out = ["results/tables/auc.csv"] + [
        f"results/tables/{d}.{ext}" for d in DATASETS for ext in ("csv", "md", "html")
    ]
    if ENCODER_SPECS:
        out += [
            f"results/tables/encoders/{d}.{ext}"
            for d in DATASETS
            for ext in ("csv", "md")
        ]
    return out


def figure_targets():
    out = [f"results/figures/{d}/{ref}/{query}/pr.png" for d, ref, query in PAIRS]
    if ENCODER_SPECS:
        out += [f"results/figures/{d}/encoders.png" for d in DATASETS]
    return out


def get_final_output():
    return table_targets() + figure_targets() + dataset_targets() + curated_targets()


# ---- tables and report -------------------------------------------------------------------------
import shlex  # noqa: E402

import yaml  # noqa: E402

from vprscale.io import save_text  # noqa: E402

TABLES = Path("results/tables")
MERGED_TABLE = TABLES / "auc.csv"
# written on success; read only by check_report_inputs (for its message)
LAST_RUN = Path("results/.last_run.yaml")

if MERGED_TABLE.stem in DATASETS:
    raise WorkflowError(
        f"dataset name {MERGED_TABLE.stem!r} is reserved: {MERGED_TABLE} is the merged table of "
        "all datasets (results/tables/{dataset}.csv is one dataset's); rename the dataset"
    )


def dataset_records(wildcards):
    """The evaluation records of one dataset's table: its pairs x the config's methods."""
    return [
        f
        for d, ref, query in PAIRS
        if d == wildcards.dataset
        for f in _pair_outputs("evaluation", "json", d, ref, query)
    ]


def merged_tables():
    """The dataset tables that auc.csv merges: this config's, then every other dataset table that
    runs of other configs left in results/tables/ (sorted). All are declared inputs, so that a
    new, updated or deleted dataset table reruns the merge.
    """
    own = [str(TABLES / f"{d}.csv") for d in DATASETS]
    others = sorted(
        str(p)
        for p in TABLES.glob("*.csv")
        if p.stem not in DATASETS and p != MERGED_TABLE and not p.name.startswith(".")
    )
    return own + others


def _relative(path):
    path, here = Path(path), Path.cwd()
    return str(path.relative_to(here) if path.is_relative_to(here) else path)


def _config_args():
    """This run's config as command-line words: --configfile FILE... --config KEY=VALUE..."""
    words = []
    if workflow.overwrite_configfiles:
        words += ["--configfile", *map(_relative, workflow.overwrite_configfiles)]
    if workflow.config_settings.config_args:
        words += ["--config", *map(str, workflow.config_settings.config_args)]
    return words


def record_last_run():
    """Note the config of this successful run in results/.last_run.yaml. Nothing that a run
    computes reads it: only check_report_inputs, to name the config in its message.
    """
    save_text(
        LAST_RUN,
        yaml.safe_dump(
            {"args": _config_args(), "datasets": list(DATASETS)}, sort_keys=False
        ),
    )


def _report_file():
    """The FILE of `snakemake --report [FILE]`, or None when not making a report (or when
    --report-after-run makes it after running). The Snakefile is not told: read sys.argv.
    """
    args = sys.argv[1:]
    if "--report-after-run" in args:
        return None
    for i, arg in enumerate(args):
        if arg.startswith("--report="):
            return arg.partition("=")[2]
        if arg == "--report":
            following = args[i + 1] if i + 1 < len(args) else ""
            return (
                following
                if following and not following.startswith("-")
                else "report.html"
            )
    return None


def check_report_inputs():
    """Stop `snakemake --report` early, with a one-line message, when the report files of this
    config do not exist (Snakemake builds the report from the DAG of the config it is given, and
    a missing report file is an error): typically the results are of a run with another
    --configfile, which the message names if results/.last_run.yaml recorded it.
    """
    report_file = _report_file()
    if report_file is None:
        return
    missing = [f for f in table_targets() + figure_targets() if not Path(f).exists()]
    if not missing:
        return
    what = (
        f"snakemake --report: {len(missing)} report file(s) of this config are missing "
        f"(e.g. {missing[0]})"
    )
    here = _config_args()
    last = None
    if LAST_RUN.is_file():
        try:
            last = yaml.safe_load(LAST_RUN.read_text())["args"]
        except (OSError, yaml.YAMLError, KeyError, TypeError):
            pass
    if last is not None and last != here:
        used = shlex.join(last) if last else "the default config (no --configfile)"
        raise WorkflowError(
            f"{what}; the last successful run used {used}: make its report with "
            f"`snakemake --report {shlex.join([report_file, *last])}`, or run this config first"
        )
    raise WorkflowError(
        f"{what}: pass the --configfile of the run whose report you want "
        f"(`snakemake --report {report_file} --configfile <its config>`), or run this config first"
    )


check_report_inputs()


onsuccess:
    record_last_run()
