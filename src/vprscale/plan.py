"""One plan, resolved once: everything the workflow works out from a config before the first job.

:func:`resolve` validates the config (schema and semantics), checks and fingerprints every local
input, resolves the models, their cnn rows, the encoders, the sequence runs and the bag-of-words
conf, and returns a :class:`Plan`. The Snakefile calls it once, when the DAG is built; a config
error stops there, naming the key, before any job runs.

The plan then answers two kinds of question:

- **what to make**: the pairs, the wildcard values, and the target lists of each stage
  (``match_targets``, ``table_targets``, ...), so a ``*_all`` rule is one call;
- **what a job is given**: one method per rule, named like the rule (``plan.train_model(model)``,
  ``plan.evaluate(dataset, reference, query, method)``), returns that job's conf: exactly what
  its stage function reads besides its input files, merged over the stage's defaults here and
  nowhere else. The rule passes it as ``params: conf=...``, so a change to a value reruns exactly
  the jobs that read it (Snakemake's params rerun trigger), and the stage is handed nothing else.

Everything here is plain Python over the config dict (no Snakemake), so it is unit-testable.
"""

from __future__ import annotations

import csv
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from vprscale.baselines import bow
from vprscale.baselines.bow import sift as bow_sift
from vprscale.baselines.bow import tfidf as bow_tfidf
from vprscale.baselines.bow import verify as bow_verify
from vprscale.baselines.bow import vocabulary as bow_vocabulary
from vprscale.baselines.seqslam import merge_conf as merge_seqslam_conf
from vprscale.config import DEFAULT_SCHEMA, ConfigError, validate_config
from vprscale.datasets import dataset_pairs, dataset_root, dataset_spec, traverse_specs
from vprscale.datasets.loader import ground_truth_conf
from vprscale.datasets.tracking import InputState, check_inputs
from vprscale.deep.curate import resolve_curate_conf
from vprscale.deep.models import (
    ModelSpec,
    caffemodel_path,
    check_models,
    cnn_layers,
    cnn_models,
    expand_seeds,
    model_conf,
    model_specs,
    weights_label,
)
from vprscale.deep.scaling import expand_scaling, scaling_models
from vprscale.deep.train import merge_conf as merge_train_conf
from vprscale.deep.train.conf import world_batches
from vprscale.encoders.encode import EncoderSpec, cnn_rows, encoder_specs
from vprscale.eval.evaluate import merge_conf as merge_evaluation_conf
from vprscale.match.sequence import sequence_conf, sequence_runs
from vprscale.synthetic.fractals import merge_fractal_conf

TABLES = Path("results/tables")
MERGED_TABLE = TABLES / "auc.csv"
# the scaling study's table (rule scaling_table), beside the dataset tables but not one of them
SCALING_TABLE = TABLES / "scaling.csv"
# results/tables/<name>.csv that are not a dataset's table (never merged; their names are
# reserved as dataset names), and what each is
NOT_DATASET_TABLES = {
    MERGED_TABLE: "the merged table of all datasets",
    SCALING_TABLE: "the scaling study's table",
}
# the PR figure of a pair shows the pixel methods and every model at this row (layer, encoder)
FIGURE_ROWS = (("conv5", "none"),)
# frames assumed for a downloaded traverse whose count the registry does not give
UNKNOWN_FRAMES = 5000
# the preprocessing keys of seqslam: (what the preprocess jobs read of it)
PREPROCESS_KEYS = ("image_size", "patch_size")


@dataclass
class Plan:
    """A resolved config: what to make and what each job is given (see the module docstring)."""

    config: dict
    inputs: InputState
    models: dict[str, ModelSpec]
    encoders: dict[str, EncoderSpec]
    bow: dict
    seqslam: dict
    sequence_runs: list[dict]
    evaluation: dict
    curate_conf: dict  # curate:, merged
    archive_curate: dict[str, dict]  # archive -> curate: with its webcams.<a>.curate:, merged
    train_confs: dict[str, dict]  # trained model -> train: with its models.<m>.train:, merged
    weights: dict[str, str]  # model -> its weights label (the tables' weights column)
    pairs: list[tuple[str, str, str]]  # (dataset, reference, query) of every dataset
    cnn_models: list[str] = field(default_factory=list)
    model_rows: dict[str, list[tuple[str, str]]] = field(default_factory=dict)
    extract_layers: dict[str, list[str]] = field(default_factory=dict)  # model -> layers
    subsets: dict[str, dict] = field(default_factory=dict)  # scaling: store -> its conf
    scaling: dict[str, dict] = field(default_factory=dict)  # scaling: model -> its point

    # ---- the config's lists ------------------------------------------------------------------
    @property
    def datasets(self) -> dict:
        return self.config["datasets"]

    @property
    def webcams(self) -> dict:
        return self.config["webcams"]

    @property
    def fractals(self) -> dict:
        return self.config["fractals"]

    @property
    def methods(self) -> list[str]:
        return self.config["methods"]

    @property
    def pixel_methods(self) -> list[str]:
        """Methods with one match file per pair (``{method}.npz``); cnn has one per row."""
        return [m for m in self.methods if m != "cnn"]

    @property
    def encoder_names(self) -> list[str]:
        """``none`` (a layer's flattened activations), then the configured encoders."""
        return ["none", *self.encoders]

    def traverses(self) -> list[tuple[str, str]]:
        """Every (dataset, traverse) that a pair uses, once, in pair order."""
        return list(dict.fromkeys((d, t) for d, ref, q in self.pairs for t in (ref, q)))

    def traverse_names(self) -> list[str]:
        """Every traverse of every dataset (a wildcard's values)."""
        return [t for d in self.datasets.values() for t in traverse_specs(d)]

    def frame_count(self, dataset: str, traverse: str) -> int:
        """How many frames a traverse has, as far as is known before the first job: a local
        traverse's indexed frames, a generated one's ``generate.n_frames``, else (a download)
        the registry's count in the paper, or :data:`UNKNOWN_FRAMES`. What the memory
        estimates of :mod:`vprscale.resources` scale with."""
        known = self.inputs.frames.get((dataset, traverse))
        if known is not None:
            return known
        d = self.datasets[dataset]
        if d["kind"] == "synthetic_route":
            from vprscale.synthetic.routes import resolve_route_conf

            return int(resolve_route_conf(d.get("generate", {}))["n_frames"])
        return dataset_spec(d["kind"]).frames_in_paper or UNKNOWN_FRAMES

    def generated_datasets(self) -> list[str]:
        return [
            n for n, d in self.datasets.items() if d["kind"] == "synthetic_route" and not d["root"]
        ]

    def downloaded_datasets(self) -> list[str]:
        return [
            n
            for n, d in self.datasets.items()
            if not d["root"]
            and d["kind"] != "synthetic_route"
            and dataset_spec(d["kind"]).downloads
        ]

    def generated_webcams(self) -> list[str]:
        return [
            n for n, w in self.webcams.items() if w["kind"] == "synthetic_webcams" and not w["root"]
        ]

    def cnn_groups(self) -> dict[str, tuple[tuple, list[str]]]:
        """Models grouped by their cnn rows: rule suffix -> (rows, models). One match job and one
        evaluation job per (pair, model) cover all its rows; models with the same rows share a
        rule (e.g. ``match_cnn_amosnet_hybridnet``)."""
        by_rows: dict[tuple, list[str]] = {}
        for m in self.cnn_models:
            by_rows.setdefault(tuple(self.model_rows[m]), []).append(m)
        groups = {}
        for rows, models in by_rows.items():
            networks = sorted({self.models[m].network for m in models})
            groups["_".join(networks)] = (rows, models)
        if len(groups) != len(by_rows):  # two row sets over the same networks: number them
            groups = {str(i): v for i, v in enumerate(by_rows.items())}
        return groups

    # ---- paths ---------------------------------------------------------------------------------
    def dataset_manifest(self, dataset: str) -> str | None:
        """The file that says a dataset is on disk (generated/downloaded), None for a root."""
        d = self.datasets[dataset]
        return None if d["root"] else str(dataset_root(dataset, d) / "manifest.json")

    def webcam_dir(self, archive: str) -> str:
        return self.webcams[archive]["root"] or f"resources/webcams/{archive}"

    def store_file(self, name: str) -> str:
        """The curated store a model trains on: a curated webcam archive or a fractal store."""
        if name in self.fractals:
            return f"resources/fractals/{name}/store.json"
        return f"results/curated/{name}/store.json"

    def holdout_file(self, name: str) -> str | None:
        """The held-out places a model trained on store ``name`` is validated on: the manifest
        of a generated webcam archive with ``holdout_cameras`` > 0, else None."""
        if name in self.subsets:
            name = self.subsets[name]["archive"]
        archive = self.webcams.get(name)
        if not archive or archive.get("kind") != "synthetic_webcams":
            return None
        if not (archive.get("generate") or {}).get("holdout_cameras"):
            return None
        return f"resources/webcams/{name}/manifest.json"

    def descriptor_file(self, dataset, traverse, model, encoder, reference) -> str:
        """What a cnn row of a traverse is matched from: the feature file (encoder none) or the
        encoder's descriptor file (fitted encoders: the one fitted on the pair's reference)."""
        if encoder == "none":
            return f"results/features/{dataset}/{traverse}/{model}.h5"
        base = f"results/descriptors/{dataset}/{traverse}/{model}/{encoder}"
        return f"{base}/{reference}.h5" if self.encoders[encoder].fitted else f"{base}.h5"

    def pair_outputs(self, kind, ext, dataset, reference, query, rows=None) -> list[str]:
        """Match or evaluation files of one pair: pixel methods, then cnn model x (layer,
        encoder) (those of ``rows`` only, if given), then the sequence-matched rows (cnn+seq)."""
        base = f"results/{kind}/{dataset}/{reference}/{query}"
        out = [f"{base}/{m}.{ext}" for m in self.pixel_methods]
        for model in self.cnn_models:
            for layer, encoder in self.model_rows[model]:
                if rows is None or (layer, encoder) in rows:
                    out.append(f"{base}/cnn/{model}/{layer}/{encoder}.{ext}")
        out += [
            f"{base}/cnn+seq/{r['model']}/{r['layer']}/{r['encoder']}.{ext}"
            for r in self.sequence_runs
        ]
        return out

    def similarity_inputs(self, dataset: str, reference: str, query: str) -> dict:
        """A pair's similarity figure: the match files of the pixel methods and of every model
        at FIGURE_ROWS (not the sequence-matched rows), and the pair's ground truth."""
        matches = [
            f
            for f in self.pair_outputs("matches", "npz", dataset, reference, query, FIGURE_ROWS)
            if "/cnn+seq/" not in f
        ]
        return {
            "matches": matches,
            "ground_truth": f"results/groundtruth/{dataset}/{reference}/{query}.npz",
        }

    def figure_records(self, dataset: str, reference: str, query: str) -> list[str]:
        """The records a pair's PR figure shows: pixel methods, every model at FIGURE_ROWS."""
        return self.pair_outputs("evaluation", "json", dataset, reference, query, FIGURE_ROWS)

    def dataset_records(self, dataset: str) -> list[str]:
        """The evaluation records of one dataset's table: its pairs x the config's methods."""
        return [
            f
            for d, ref, query in self.pairs
            if d == dataset
            for f in self.pair_outputs("evaluation", "json", d, ref, query)
        ]

    def table_mismatches(self) -> list[str]:
        """The dataset tables on disk whose rows are not the rows this config makes (counted
        per pair and method), each as ``"<table>: <what it has> where this config makes
        <what>"``; e.g. a table of a run with ``--config methods=[sad]``."""
        out = []
        for d in self.datasets:
            path = TABLES / f"{d}.csv"
            if not path.is_file():
                continue
            made = Counter(_record_method(f) for f in self.dataset_records(d))
            with open(path, newline="") as fh:
                have = Counter(row.get("method", "") for row in csv.DictReader(fh))
            if have != made:
                out.append(f"{path} has {_counts(have)} where this config makes {_counts(made)}")
        return out

    def merged_tables(self) -> list[str]:
        """The dataset tables that auc.csv merges: this config's, then every other dataset table
        that runs of other configs left in results/tables/ (sorted), never auc.csv itself or the
        scaling study's table (which reads auc.csv). All are declared inputs, so that a new,
        updated or deleted dataset table reruns the merge."""
        own = [str(TABLES / f"{d}.csv") for d in self.datasets]
        others = sorted(
            str(p)
            for p in TABLES.glob("*.csv")
            if p.stem not in self.datasets
            and p not in NOT_DATASET_TABLES
            and not p.name.startswith(".")
        )
        return own + others

    # ---- targets of the *_all rules ------------------------------------------------------------
    def dataset_targets(self) -> list[str]:
        """Datasets on disk, every used traverse's index and every pair's ground truth."""
        out = [
            str(dataset_root(n, self.datasets[n]) / "manifest.json")
            for n in self.generated_datasets() + self.downloaded_datasets()
        ]
        out += [f"resources/webcams/{n}/manifest.json" for n in self.generated_webcams()]
        out += [f"results/index/{d}/{t}.json" for d, t in self.traverses()]
        out += [f"results/groundtruth/{d}/{ref}/{q}.npz" for d, ref, q in self.pairs]
        return out

    def curated_targets(self) -> list[str]:
        stores = {s.train_on for s in self.models.values() if s.trained}
        return [self.store_file(s) for s in sorted(stores)] + [
            f"results/curated/{a}/store.json" for a in self.webcams
        ]

    def model_targets(self) -> list[str]:
        """Every model file: the trained networks and their controls."""
        return [f"results/models/{m}/model.pt" for m in self.models]

    def feature_targets(self) -> list[str]:
        return [
            f"results/features/{d}/{t}/{m}.h5" for d, t in self.traverses() for m in self.cnn_models
        ]

    def descriptor_targets(self) -> list[str]:
        """Every encoder's descriptor files (and so its fitted states) of every pair."""
        out = [
            self.descriptor_file(d, traverse, model, name, ref)
            for d, ref, query in self.pairs
            for name, spec in self.encoders.items()
            for model in spec.models
            for traverse in (ref, query)
        ]
        return list(dict.fromkeys(out))

    def match_targets(self) -> list[str]:
        return [f for p in self.pairs for f in self.pair_outputs("matches", "npz", *p)]

    def evaluation_targets(self) -> list[str]:
        return [f for p in self.pairs for f in self.pair_outputs("evaluation", "json", *p)]

    def table_targets(self) -> list[str]:
        """auc.csv (all datasets' rows), each dataset's table as CSV, Markdown and HTML, and with
        encoders configured, each dataset's encoder comparison."""
        out = [str(MERGED_TABLE)] + [
            f"results/tables/{d}.{ext}" for d in self.datasets for ext in ("csv", "md", "html")
        ]
        if self.encoders:
            out += [
                f"results/tables/encoders/{d}.{ext}" for d in self.datasets for ext in ("csv", "md")
            ]
        if self.model_rows:
            out += [
                f"results/tables/layers/{d}.{ext}" for d in self.datasets for ext in ("md", "html")
            ]
        out += [f"results/tables/summary/{d}.md" for d in self.datasets]
        return out

    def figure_targets(self) -> list[str]:
        out = [f"results/figures/{d}/{ref}/{q}/pr.png" for d, ref, q in self.pairs]
        if self.encoders:
            out += [f"results/figures/{d}/encoders.png" for d in self.datasets]
        if self.model_rows:
            out += [f"results/figures/{d}/layers.png" for d in self.datasets]
        out += [f"results/figures/{d}/summary.png" for d in self.datasets]
        out += [f"results/figures/{d}/{ref}/{q}/similarity.png" for d, ref, q in self.pairs]
        out += [
            f"results/figures/models/{m}/{kind}.png"
            for m in self.cnn_models
            for kind in ("filters", "patches")
        ]
        if self.cnn_models and any(
            (layer, enc) in self.model_rows[self._deciding_model()] for layer, enc in FIGURE_ROWS
        ):
            out += [f"results/figures/{d}/{ref}/{q}/heatmaps.png" for d, ref, q in self.pairs]
        return out

    def scaling_targets(self) -> list[str]:
        """The scaling study's table and figure, when ``scaling:`` names a model."""
        if not self.scaling:
            return []
        return [
            str(SCALING_TABLE),
            "results/tables/scaling.md",
            "results/figures/scaling.png",
        ]

    def report_targets(self) -> list[str]:
        """The report's landing text of each dataset (what was run, the headline table), which
        ``workflow/report/workflow.rst`` includes."""
        return [f"results/report/{d}.rst" for d in self.datasets]

    def final_targets(self) -> list[str]:
        return (
            self.table_targets()
            + self.figure_targets()
            + self.report_targets()
            + self.dataset_targets()
            + self.curated_targets()
            + self.scaling_targets()
        )

    # ---- each rule's conf: datasets.smk --------------------------------------------------------
    def generate_route_benchmark(self, dataset: str) -> dict:
        return self.datasets[dataset].get("generate", {})

    def download_dataset(self, dataset: str) -> dict:
        d = self.datasets[dataset]
        return {"dataset": dataset, "kind": d["kind"]}

    def generate_webcams(self, archive: str) -> dict:
        return self.webcams[archive].get("generate", {})

    def index_traverse(self, dataset: str, traverse: str) -> dict:
        """What a traverse's image list depends on: where it lies and which files are frames."""
        d = self.datasets[dataset]
        t = traverse_specs(d)[traverse]
        return {
            "dataset": dataset,
            "traverse": traverse,
            "kind": d["kind"],
            "root": d["root"],
            "path": t.path,
            "pattern": t.pattern,
            "fingerprint": self.inputs.traverse_fingerprint(dataset, traverse),
        }

    def ground_truth(self, dataset: str, reference: str, query: str) -> dict:
        d = self.datasets[dataset]
        specs = traverse_specs(d)
        return {
            "dataset": dataset,
            "reference": reference,
            "query": query,
            "kind": d["kind"],
            "root": d["root"],
            "ground_truth": ground_truth_conf(d),
            "traverses": {
                t: {
                    "path": specs[t].path,
                    "pattern": specs[t].pattern,
                    "positions": specs[t].positions,
                }
                for t in (reference, query)
            },
            "fingerprint": self.inputs.pair_fingerprint(dataset, reference, query),
        }

    # ---- deep.smk ------------------------------------------------------------------------------
    def curate(self, archive: str) -> dict:
        return {
            "curate": self.archive_curate.get(archive, self.curate_conf),
            "root": self.webcam_dir(archive),
            "fingerprint": self.inputs.archive_fingerprint(archive),
        }

    def generate_fractals(self, fractal: str) -> dict:
        return merge_fractal_conf(self.fractals[fractal].get("generate", {}))

    def download_weights(self, weightfile: str) -> dict:
        return {"name": weightfile}

    def init_model(self, model: str) -> dict:
        """What a model's initial weights depend on (the resolved ``models:`` entry)."""
        return model_conf(self.config, model)

    def subset_store(self, subset: str) -> dict:
        return dict(self.subsets[subset])

    def scaling_table(self) -> dict:
        sc = self.config["scaling"]
        return {
            "points": self.scaling,
            "rows": sc.get("rows", []),
            "control": scaling_control(self, sc["model"]) if self.scaling else None,
            # auc.csv also merges tables other configs left (merged_tables): their rows of a
            # model of the same name (a control of another front end, say) are not this run's
            "datasets": list(self.datasets),
        }

    def train_model(self, model: str) -> dict:
        return {"model": self.init_model(model), "train": self.train_confs[model]}

    def extract_features(self, model: str) -> dict:
        c = self.config["cnn"]
        return {
            "model": model,
            "weights": self.weights[model],
            "layers": self.extract_layers[model],
            # what the model file must say it is (a results tree copied without Snakemake's
            # metadata keeps a model.pt of an older config that no rerun trigger sees)
            "expect": self.model_file_expect(model),
            "dtype": c["feature_dtype"],
            "batch_size": c["batch_size"],
            "channels_last": c["channels_last"],
        }

    def model_file_expect(self, model: str) -> dict:
        """The meta a model file of ``model`` must have for the configured model (its network,
        input size, front end and weights label), checked by
        :func:`vprscale.deep.extract.check_model_meta`."""
        spec = self.models[model]
        return {
            "network": spec.network,
            "input_size": spec.input_size,
            "input_norm": spec.input_norm,
            "weights": self.weights[model],
        }

    def model_init_inputs(self, model: str) -> dict:
        """What a model's initial weights are read from: a caffemodel, another model, or nothing;
        and its mean image (``mean_file``), if any."""
        spec = self.models[model]
        mean = {"mean": spec.mean_file} if spec.mean_file else {}
        if spec.caffemodel:
            return {"caffemodel": str(caffemodel_path(spec.caffemodel)), **mean}
        if spec.init_from:
            return {"init": f"results/models/{spec.init_from}/model.pt", **mean}
        return mean

    # ---- baselines.smk -------------------------------------------------------------------------
    def seqslam_preprocess(self) -> dict:
        return {k: self.seqslam[k] for k in PREPROCESS_KEYS}

    openseqslam_preprocess = seqslam_preprocess

    def sad_difference(self) -> dict:
        return {"chunk_size": self.config["matching"]["chunk_size"]}

    openseqslam_difference = sad_difference

    def match_seqslam(self) -> dict:
        return dict(self.seqslam)

    match_seqslam_improved = match_seqslam

    def match_sad(self) -> dict:
        """The matching settings, and the preprocessing that the match file records."""
        return {"preprocess": self.seqslam_preprocess(), "matching": self.config["matching"]}

    def _bow(self, module, matching: bool = False) -> dict:
        conf = {k: self.bow[k] for k in module.CONF_KEYS}
        return {**conf, "matching": self.config["matching"]} if matching else conf

    def sift_features(self) -> dict:
        return self._bow(bow_sift)

    def bow_vocabulary(self, size: str) -> dict:
        if int(size) != self.bow["vocabulary_size"]:
            raise ValueError(
                f"bow vocabulary of size {size} asked for, but bow.vocabulary_size is "
                f"{self.bow['vocabulary_size']}"
            )
        return self._bow(bow_vocabulary)

    def bow_encode(self) -> dict:
        return self._bow(bow_tfidf)

    def match_bow(self) -> dict:
        return {"matching": self.config["matching"]}

    def verify_bow(self) -> dict:
        return self._bow(bow_verify)

    # ---- encoders.smk --------------------------------------------------------------------------
    def encode(self, encoder: str, model: str) -> dict:
        """What an encoder's stages depend on and are given: its resolved conf, the model's
        labels, its plugin file and the chunk size (``fit_<name>`` and ``encode_<name>``)."""
        spec = self.encoders[encoder]
        return {
            "encoder": encoder,
            "type": spec.type,
            "conf": spec.conf,
            "labels": spec.layers[model],
            "plugin": spec.plugin,
            "chunk_size": self.config["cnn"]["encode_chunk"],
        }

    fit_encoder = encode

    # ---- match.smk -----------------------------------------------------------------------------
    def match_cnn(self, model: str) -> dict:
        rows = [
            {
                "layer": layer,
                "encoder": encoder,
                "metric": (
                    self.config["cnn"]["metric"]
                    if encoder == "none"
                    else self.encoders[encoder].metric
                ),
            }
            for layer, encoder in self.model_rows[model]
        ]
        return {
            "model": model,
            "weights": self.weights[model],
            "rows": rows,
            "matching": self.config["matching"],
        }

    def match_sequence(self) -> dict:
        return sequence_conf(self.config)

    # ---- eval.smk ------------------------------------------------------------------------------
    def _labels(self, model: str, layer: str, encoder: str) -> dict:
        return {
            "model": model,
            "network": self.models[model].network,
            "layer": layer,
            "encoder": encoder,
            "weights": self.weights[model],
        }

    def evaluate(self, dataset: str, reference: str, query: str, method: str) -> dict:
        pair = {"dataset": dataset, "reference": reference, "query": query}
        return {"evaluation": self.evaluation, "labels": {**pair, "method": method}}

    def evaluate_cnn(self, dataset: str, reference: str, query: str, model: str) -> dict:
        """The labels of a model's evaluation records, one per cnn row (layer, encoder)."""
        pair = {"dataset": dataset, "reference": reference, "query": query, "method": "cnn"}
        return {
            "evaluation": self.evaluation,
            "labels": [
                {**pair, **self._labels(model, layer, encoder)}
                for layer, encoder in self.model_rows[model]
            ],
        }

    def evaluate_sequence(self, dataset, reference, query, model, layer, encoder) -> dict:
        pair = {"dataset": dataset, "reference": reference, "query": query, "method": "cnn+seq"}
        return {
            "evaluation": self.evaluation,
            "labels": {**pair, **self._labels(model, layer, encoder)},
        }

    def dataset_table(self, dataset: str) -> dict:
        return {"dataset": dataset, "recall_ks": self.config["evaluation"]["recall_ks"]}

    def auc_table(self) -> dict:
        return {}

    def encoder_table(self, dataset: str) -> dict:
        return {"dataset": dataset, "order": list(self.encoders)}

    def pr_figure(self) -> dict:
        return {}

    def _figures(self, kind: str) -> dict:
        """The ``figures.<kind>`` section (its defaults filled in by the schema at resolve)."""
        return self.config["figures"][kind]

    def internals_pool(self) -> tuple[str, str]:
        """The (dataset, traverse) whose frames the network figures search for patches:
        ``figures.internals.images``, else the first pair's reference."""
        conf = self._figures("internals")["images"]
        if conf:
            return conf["dataset"], conf["traverse"]
        d, ref, _ = self.pairs[0]
        return d, ref

    def network_figure_inputs(self, model: str) -> dict:
        d, t = self.internals_pool()
        return {"model": f"results/models/{model}/model.pt", "index": f"results/index/{d}/{t}.json"}

    def network_figure(self, model: str) -> dict:
        conf = self._figures("internals")
        return {
            "model": model,
            "layers": list(conf["layers"]),
            "filters_per_layer": conf["filters_per_layer"],
            "k": conf["k"],
            "max_images": conf["max_images"],
        }

    def _deciding_model(self) -> str:
        """The first cnn model trained on places (weights ``...trained:<archive>``), else the
        first not random-init (e.g. pre-trained), else the first."""
        placed = [m for m in self.cnn_models if "trained:" in self.weights.get(m, "")]
        other = [m for m in self.cnn_models if self.weights.get(m) != "random-init"]
        return (placed or other or self.cnn_models)[0]

    def heatmap_inputs(self, dataset: str, reference: str, query: str) -> dict:
        layer, encoder = FIGURE_ROWS[0]
        model = self._deciding_model()
        base = f"results/matches/{dataset}/{reference}/{query}"
        return {
            "models": [f"results/models/{m}/model.pt" for m in self.cnn_models],
            "reference": f"results/index/{dataset}/{reference}.json",
            "query": f"results/index/{dataset}/{query}.json",
            "matches": f"{base}/cnn/{model}/{layer}/{encoder}.npz",
            "ground_truth": f"results/groundtruth/{dataset}/{reference}/{query}.npz",
        }

    def heatmap_figure(self, dataset: str, reference: str, query: str) -> dict:
        conf = self._figures("heatmaps")
        return {
            "dataset": dataset,
            "reference": reference,
            "query": query,
            "layer": conf["layer"],
            "queries": conf["queries"],
            "models": list(self.cnn_models),
            "decided_by": self._deciding_model(),
        }

    def similarity_figure(self) -> dict:
        return {"max_side": self._figures("similarity")["max_side"]}

    def summary(self, dataset: str) -> dict:
        return {"dataset": dataset, "metric": self._figures("layers")["metric"]}

    def pivot_table(self, dataset: str) -> dict:
        return {"dataset": dataset, "metric": self._figures("layers")["metric"]}

    def report_landing(self, dataset: str) -> dict:
        """What was run on ``dataset``, for the report's landing text (``vprscale.eval.landing``):
        where the dataset comes from and its pairs, the methods, encoders and sequence runs,
        every cnn model with its network, weights and role, and the evaluation settings;
        ``metric``: the headline's value."""
        d = self.datasets[dataset]
        if d["root"]:
            source = f"local folder {d['root']}"
        elif d["kind"] == "synthetic_route":
            source = "generated offline"
        else:
            source = f"downloaded to resources/datasets/{dataset}"
        models = [
            {
                "name": m,
                "network": self.models[m].network,
                "weights": self.weights[m],
                "control": self.weights[m] == "random-init",
                "layers": list(dict.fromkeys(layer for layer, _ in self.model_rows[m])),
            }
            for m in self.cnn_models
        ]
        ev = self.evaluation
        return {
            "run": {
                "dataset": {
                    "name": dataset,
                    "kind": d["kind"],
                    "source": source,
                    "pairs": [[ref, q] for ds, ref, q in self.pairs if ds == dataset],
                },
                "methods": list(self.methods),
                "encoders": list(self.encoders),
                "sequence": [
                    f"{r['model']} {r['layer']}/{r['encoder']}" for r in self.sequence_runs
                ],
                "models": models,
                "evaluation": {k: ev.get(k) for k in ("recall_ks", "bootstrap", "ci")},
            },
            "metric": self._figures("layers")["metric"],
        }

    def layer_figure(self, dataset: str) -> dict:
        conf = self._figures("layers")
        encoder = conf["encoder"] or ("multiscale" if "multiscale" in self.encoders else "none")
        return {"dataset": dataset, "encoder": encoder, "metric": conf["metric"]}


def _record_method(record: str) -> str:
    """The method of an evaluation record's path (``.../{query}/{method}.json``, or
    ``.../{query}/cnn/...`` and ``.../{query}/cnn+seq/...``)."""
    rest = Path(record).parts[5:]  # results/evaluation/{dataset}/{reference}/{query}/...
    return rest[0] if len(rest) > 1 else Path(rest[0]).stem


def _counts(counter: Counter) -> str:
    rows = sum(counter.values())
    return f"{rows} row(s) (" + ", ".join(f"{m} {n}" for m, n in sorted(counter.items())) + ")"


def _merge_stage_confs(config: dict) -> tuple[dict, dict[str, dict], dict[str, dict]]:
    """``curate:`` (and, per webcam archive with its own ``webcams.<a>.curate:``, that merged
    over it) and, per trained model, ``train:`` with its own ``models.<m>.train:``, merged here,
    before the first job: a bad key or value otherwise surfaced inside the job, after Snakemake
    had already deleted the ``model.pt`` or ``store.json`` it was to replace."""

    def merged(key, merge, conf):
        try:
            return merge(conf)
        except (ValueError, TypeError) as err:
            raise ConfigError(f"config key {key}: {err}") from None

    curate = merged("curate", resolve_curate_conf, config["curate"])
    archive_curate = {
        a: merged(f"webcams.{a}.curate", resolve_curate_conf, {**config["curate"], **w["curate"]})
        for a, w in config["webcams"].items()
        if w.get("curate")
    }
    trained = [m for m, entry in config["models"].items() if entry.get("train_on")]
    if trained or config["train"]:
        merged("train", merge_train_conf, config["train"])
    train = {
        m: merged(
            f"models.{m}.train",
            merge_train_conf,
            {**config["train"], **config["models"][m].get("train", {})},
        )
        for m in trained
    }
    return curate, archive_curate, train


def resolve(config: dict, schema: str | Path | dict = DEFAULT_SCHEMA) -> Plan:
    """Validate ``config`` in place (filling the schema's defaults) and resolve its plan.

    Raises :class:`vprscale.config.ConfigError` naming the config key (or the file) for any
    problem: schema, semantics, local inputs, models, encoders, sequence runs, bow settings.
    """
    try:
        validate_config(config, schema)
        for table, what in NOT_DATASET_TABLES.items():
            if table.stem in config["datasets"]:
                raise ConfigError(
                    f"dataset name {table.stem!r} is reserved: {table} is {what} "
                    "(results/tables/{dataset}.csv is one dataset's); rename the dataset"
                )
        expand_seeds(config)
        subsets = expand_scaling(config)
        check_models(config, set(subsets))
        curate, archive_curate, train = _merge_stage_confs(config)
        inputs = check_inputs(config)
        encoders = encoder_specs(config)
        plan = Plan(
            config=config,
            inputs=inputs,
            models=model_specs(config),
            encoders=encoders,
            bow=bow.merge_bow_conf(config.get("bow")),
            seqslam=merge_seqslam_conf(
                {**config["seqslam"], "chunk_size": config["matching"]["chunk_size"]}
            ),
            sequence_runs=sequence_runs(config, encoders),
            evaluation=merge_evaluation_conf(config["evaluation"]),
            curate_conf=curate,
            archive_curate=archive_curate,
            train_confs=train,
            weights={m: weights_label(config, m) for m in config["models"]},
            pairs=[
                (d, ref, query)
                for d, dconf in config["datasets"].items()
                for ref, query in dataset_pairs(dconf)
            ],
        )
    except ConfigError:
        raise
    except ValueError as err:
        raise ConfigError(str(err)) from None
    plan.subsets = subsets
    points = scaling_models(config)
    plan.cnn_models = cnn_models(config) if "cnn" in plan.methods else []
    if plan.cnn_models:
        plan.cnn_models += [m for m in points if m not in plan.cnn_models]
    plan.model_rows = {m: cnn_rows(config, m, encoders) for m in plan.cnn_models}
    plan.extract_layers = {m: cnn_layers(config, m) for m in plan.cnn_models}
    try:
        _restrict_scaling_rows(plan, points)
        _check_place_layers(plan)
        _check_world_batches(plan)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    return plan


def _check_world_batches(plan: Plan) -> None:
    """``train.supcon.batch_by: world`` needs an archive that says which cameras share a
    street: a synthetic one with ``generate.cameras_per_world`` > 1 (and its manifest, which a
    model gets with ``holdout_cameras``)."""
    for model, conf in plan.train_confs.items():
        if not world_batches(conf):
            continue
        store = plan.models[model].train_on
        name = plan.subsets[store]["archive"] if store in plan.subsets else store
        generate = (plan.webcams.get(name) or {}).get("generate") or {}
        if int(generate.get("cameras_per_world") or 1) < 2 or plan.holdout_file(store) is None:
            raise ValueError(
                f"config key train.supcon.batch_by (model {model}): 'world' draws a batch from "
                f"the cameras of few streets, but webcams.{name} does not say which cameras share "
                "one: it must be a synthetic archive with generate.cameras_per_world > 1 and "
                "generate.holdout_cameras > 0 (or set batch_by: place)"
            )


def _check_place_layers(plan: Plan) -> None:
    """A model validated on held-out places must have its ``train.place_layer``; one selected
    on them (``train.select: places``) must have held-out places."""
    from vprscale.deep.nets import NETWORKS

    for model, conf in plan.train_confs.items():
        spec = plan.models[model]
        if plan.holdout_file(spec.train_on) is None:
            if conf["select"] == "places":
                raise ValueError(
                    f"config key train.select (model {model}): 'places' selects the weights on "
                    f"held-out places, but its training data {spec.train_on!r} has none (a "
                    "synthetic webcam archive with generate.holdout_cameras has them; else set "
                    f"models.{model}.train.select: last)"
                )
            continue
        layers = NETWORKS[spec.network].feature_layers
        if conf["place_layer"] not in layers:
            raise ValueError(
                f"config key train.place_layer (model {model}): {conf['place_layer']!r} is not a "
                f"layer of {spec.network}; expected one of {', '.join(layers)}"
            )


def scaling_control(plan: Plan, base: str) -> str | None:
    """The random-init control the scaling study's points are read against: an untrained,
    random-init cnn model of ``base``'s network, front end and input size (``base``'s own seed
    first, as ``amosnet_random`` is ``amosnet``'s initial weights), or None if none is run."""
    spec = plan.models[base]
    candidates = [
        m
        for m in plan.cnn_models
        if plan.weights.get(m) == "random-init"
        and plan.models[m].network == spec.network
        and plan.models[m].input_norm == spec.input_norm
        and plan.models[m].input_size == spec.input_size
    ]
    candidates.sort(key=lambda m: (plan.models[m].seed != spec.seed, m))
    return candidates[0] if candidates else None


def _restrict_scaling_rows(plan: Plan, points: dict[str, dict]) -> None:
    """The scaling study's models get ``scaling.rows`` only (their layers extracted, their
    encoders run), and their points (``plan.scaling``) what the table needs."""
    sc = plan.config.get("scaling") or {}
    wanted = [(r["layer"], r["encoder"]) for r in sc.get("rows", [])]
    for model, point in points.items():
        spec = plan.models[model]
        plan.scaling[model] = {
            **point,
            "weights": plan.weights[model],
            "iterations": plan.train_confs[model]["iterations"],
            "place_layer": plan.train_confs[model]["place_layer"],
        }
        if model not in plan.model_rows:
            continue
        rows = plan.model_rows[model]
        missing = [r for r in wanted if r not in rows]
        if missing:
            layer, encoder = missing[0]
            raise ValueError(
                f"config key scaling.rows: ({layer}, {encoder}) is not a cnn row of "
                f"{spec.network} (its rows: {', '.join(f'{a}/{b}' for a, b in rows)})"
            )
        plan.model_rows[model] = wanted
        for name, enc in plan.encoders.items():
            labels = [layer for layer, e in wanted if e == name]
            if model in enc.layers:
                enc.layers[model] = labels
        plan.extract_layers[model] = [
            x for x in plan.extract_layers[model] if any(x in lab.split("+") for lab, _ in wanted)
        ]
