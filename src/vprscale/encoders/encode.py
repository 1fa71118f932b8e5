"""Encoder stages: cached layer activations -> descriptors, per (dataset, traverse, model, encoder).

The config's ``encoders:`` section names the encoders to run (:mod:`vprscale.encoders` has the
registry)::

    encoders:
      multiscale: {}                         # defaults: every conv layer of every cnn model
      crosslayer: {pca_dim: 32}              # an encoder conf key
      holistic: {pooling: max, models: [amosnet]}
      toy: {plugin: my_encoders/toy.py, layers: [conv5]}   # an encoder of your own
      ms_vprbench: {type: multiscale, cells: vprbench}     # a second setting of one encoder

Keys every entry may have besides the encoder's own conf: ``type`` (the registered encoder it
runs; default: the entry's name, so two settings of one encoder can sit side by side under two
names, the way hloc keeps a conf's name apart from its model's), ``plugin`` (a Python file that
registers the encoder; a tracked input of its stages), ``models`` (default: every cnn model) and
``layers`` (layer labels, default: the encoder's own choice, e.g. every conv layer; a label whose
layers a network does not have is skipped for that network).

Files (``results/README.md`` has the full layout)::

    results/encoders/{dataset}/{reference}/{model}/{encoder}.npz     fitted state (fitted encoders)
    results/descriptors/{dataset}/{traverse}/{model}/{encoder}.h5    descriptors (unfitted)
    results/descriptors/{dataset}/{traverse}/{model}/{encoder}/{reference}.h5   (fitted on it)

A descriptor file has one ``(N, D)`` float32 dataset per layer label, in frame order (stored
losslessly compressed, :func:`vprscale.io.h5_array_options`, as the feature cache is), and the
feature file's attributes (model, network, weights, images, index_fingerprint) plus ``encoder``,
``conf`` (JSON) and ``fitted_on``. Encoders stream over the activations ``cnn.encode_chunk``
images at a time, so memory stays bounded for long traverses.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vprscale.defaults import merge_defaults
from vprscale.encoders import METRICS, Encoder, get_encoder, load_plugin, source_layers
from vprscale.io import (
    H5_DESCRIPTOR_LEVEL,
    atomic_path,
    damaged,
    h5_array_options,
    h5py_filters,
    open_h5,
    save_npz,
)
from vprscale.log import logger

SPEC_KEYS = ("type", "plugin", "models", "layers")


@dataclass(frozen=True)
class EncoderSpec:
    """One configured encoder: its registry entry, merged conf, models and labels per model."""

    name: str
    type: str  # the registry name: the entry's `type`, or its name
    encoder: Encoder
    conf: dict
    layers: dict  # model -> [layer label]
    plugin: str | None

    @property
    def fitted(self) -> bool:
        return self.encoder.fitted(self.conf)

    @property
    def metric(self) -> str:
        return self.conf["metric"]

    @property
    def models(self) -> list[str]:
        return [m for m, labels in self.layers.items() if labels]


def conv_layers(config: dict, model: str) -> list[str]:
    """The extracted conv layers of a model (``cnn.layers`` of its network), in network order."""
    from vprscale.deep.models import cnn_layers

    return [layer for layer in cnn_layers(config, model) if layer.startswith("conv")]


def encoder_specs(config: dict) -> dict[str, EncoderSpec]:
    """The config's ``encoders:`` resolved: plugins loaded, confs merged and checked.

    Raises ``ValueError`` naming the config key for an unknown encoder, conf key, model or metric.
    """
    from vprscale.deep.models import cnn_models, layer_channels

    section = config.get("encoders") or {}
    if section and "cnn" not in config.get("methods", []):
        raise ValueError(
            "config key encoders: encoders read the cnn method's features; add cnn to methods"
        )
    models = cnn_models(config) if section else []
    specs: dict[str, EncoderSpec] = {}
    for name, entry in section.items():
        entry = dict(entry or {})
        key = f"encoders.{name}"
        plugin = entry.pop("plugin", None)
        kind = entry.pop("type", name)
        if plugin is not None:
            try:
                load_plugin(plugin)
            except FileNotFoundError as err:
                raise ValueError(f"config key {key}.plugin: {err}") from None
        try:
            encoder = get_encoder(kind)
        except KeyError as err:
            what = f"{key}.type" if kind != name else key
            raise ValueError(f"config key {what}: {err.args[0]}") from None
        wanted_models = entry.pop("models", None)
        wanted_layers = entry.pop("layers", None)
        conf = merge_defaults(encoder.default_conf, entry, f"encoder {name!r} ({key})")
        if conf["metric"] not in METRICS:
            raise ValueError(
                f"config key {key}.metric: expected one of {', '.join(METRICS)}, got "
                f"{conf['metric']!r}"
            )
        if wanted_models is None:
            wanted_models = models
        unknown = [m for m in wanted_models if m not in models]
        if unknown:
            raise ValueError(
                f"config key {key}.models: {', '.join(map(repr, unknown))} not among the cnn "
                f"models ({', '.join(models) or 'none'})"
            )
        layers = {}
        for model in wanted_models:
            convs = conv_layers(config, model)
            labels = encoder.default_layers(convs) if wanted_layers is None else wanted_layers
            layers[model] = [
                label for label in labels if all(s in convs for s in source_layers(label))
            ]
        if encoder.check is not None:
            for model, labels in layers.items():
                for label in labels:
                    channels = [layer_channels(config, model, x) for x in source_layers(label)]
                    try:
                        encoder.check(conf, channels)
                    except (ValueError, TypeError, KeyError) as err:
                        raise ValueError(
                            f"config key {key}: {err} (model {model}, layer {label})"
                        ) from None
        if not any(layers.values()):
            raise ValueError(
                f"config key {key}.layers: none of {wanted_layers} is a conv layer that is "
                f"extracted for {', '.join(wanted_models) or 'any model'}"
            )
        specs[name] = EncoderSpec(name, kind, encoder, conf, layers, plugin)
    return specs


class FeatureChunks:
    """Callable over a feature file: each call iterates its chunks ``[array per source layer]``."""

    def __init__(self, path: str | Path, layers: list[str], chunk_size: int):
        self.path, self.layers, self.chunk_size = Path(path), list(layers), int(chunk_size)
        with open_h5(self.path, "feature file") as h5:
            missing = [layer for layer in self.layers if layer not in h5]
            if missing:
                raise KeyError(
                    f"{self.path}: no layer(s) {', '.join(missing)}; it has {', '.join(h5.keys())}"
                )
            counts = {len(h5[layer]) for layer in self.layers}
            self.attrs = dict(h5.attrs)
        if len(counts) != 1:
            raise ValueError(f"{self.path}: layers {self.layers} have different image counts")
        self.n_images = counts.pop()

    def __call__(self) -> Iterator[list[np.ndarray]]:
        with open_h5(self.path, "feature file") as h5:
            for start in range(0, self.n_images, self.chunk_size):
                stop = min(start + self.chunk_size, self.n_images)
                try:
                    chunk = [np.asarray(h5[x][start:stop], dtype=np.float32) for x in self.layers]
                except OSError as err:  # a data block past a truncated end
                    raise damaged(self.path, "feature file", err) from None
                yield chunk


def _encoder(conf: dict) -> Encoder:
    """The registry entry of a stage conf's encoder ``type`` (its plugin loaded first)."""
    if conf["plugin"]:
        load_plugin(conf["plugin"])
    return get_encoder(conf["type"])


def fit_encoder(conf: dict, inputs: dict, output: str | Path) -> dict[str, dict]:
    """Rules ``fit_<encoder>``: fit an encoder on one traverse's features, for every layer label;
    the workflow passes the pair's reference traverse only.

    conf (from :meth:`vprscale.plan.Plan.encode`): ``encoder`` (the entry's name), ``type`` (its
    registry name), ``conf`` (its merged conf), ``labels``, ``plugin``, ``chunk_size``; inputs:
    ``features`` (and ``plugin``, tracked only). Takes the resolved conf rather than the config,
    so that a job imports no network code.
    """
    name, features, labels, chunk_size = (
        conf["encoder"],
        inputs["features"],
        conf["labels"],
        conf["chunk_size"],
    )
    encoder, conf = _encoder(conf), conf["conf"]
    if not encoder.fitted(conf):
        raise ValueError(f"encoder {name!r} with conf {conf} has nothing to fit")
    states, arrays = {}, {}
    for label in labels:
        chunks = FeatureChunks(features, source_layers(label), chunk_size)
        t0 = time.perf_counter()
        state = encoder.fit(chunks, conf)
        states[label] = state
        arrays.update({f"{label}/{k}": np.asarray(v) for k, v in state.items()})
        logger.info(
            "fitted %s on %s of %s (%d images) in %.2f s",
            name,
            label,
            features,
            chunks.n_images,
            time.perf_counter() - t0,
        )
    meta = {"encoder": name, "conf": conf, "fitted_on": str(features), "labels": list(labels)}
    save_npz(output, meta=np.array(json.dumps(meta)), **arrays)
    return states


def load_state(path: str | Path, label: str) -> dict[str, np.ndarray]:
    """The fitted state of one layer label from a fit stage's ``.npz``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"fitted encoder state not found: {path}")
    with np.load(path) as data:
        prefix = f"{label}/"
        state = {k[len(prefix) :]: data[k] for k in data.files if k.startswith(prefix)}
        meta = json.loads(str(data["meta"])) if "meta" in data.files else {}
    if not state:
        raise KeyError(f"{path}: no fitted state for layer {label!r}; it has {meta.get('labels')}")
    return state


def encode(conf: dict, inputs: dict, output: str | Path) -> dict[str, tuple[int, ...]]:
    """Rules ``encode_<encoder>``: encode one traverse's features: one ``(N, D)`` dataset per
    label, streaming ``chunk_size`` images at a time.

    conf: as :func:`fit_encoder`'s; inputs: ``features``, and ``state`` (the fitted state on the
    pair's reference) for a fitted encoder.
    """
    h5py = h5py_filters()

    name, features, labels, chunk_size = (
        conf["encoder"],
        inputs["features"],
        conf["labels"],
        conf["chunk_size"],
    )
    state_file = inputs.get("state")
    encoder, conf = _encoder(conf), conf["conf"]
    fitted = encoder.fitted(conf)
    if fitted and state_file is None:
        raise ValueError(f"encoder {name!r} is fitted: its state file is needed")
    shapes = {}
    t0 = time.perf_counter()
    with atomic_path(output) as tmp, h5py.File(tmp, "w") as out:
        attrs = {}
        for label in labels:
            chunks = FeatureChunks(features, source_layers(label), chunk_size)
            attrs = chunks.attrs
            state = load_state(state_file, label) if fitted else None
            dataset = None
            done = 0
            for maps in chunks():
                desc = np.asarray(encoder.encode(maps, conf, state), dtype=np.float32)
                if desc.ndim != 2 or len(desc) != len(maps[0]):
                    raise ValueError(
                        f"encoder {name!r} returned shape {desc.shape} for {len(maps[0])} images "
                        f"of {label}; expected (n_images, D)"
                    )
                if not np.isfinite(desc).all():
                    raise ValueError(
                        f"encoder {name!r} gave non-finite values on {label} of {features}"
                    )
                if dataset is None:
                    shape = (chunks.n_images, desc.shape[1])
                    dataset = out.create_dataset(
                        label,
                        shape=shape,
                        dtype=np.float32,
                        **h5_array_options(shape, np.float32, H5_DESCRIPTOR_LEVEL),
                    )
                elif desc.shape[1] != dataset.shape[1]:
                    raise ValueError(
                        f"encoder {name!r} gave {desc.shape[1]} dimensions on a chunk of {label} "
                        f"after {dataset.shape[1]} on the first"
                    )
                dataset[done : done + len(desc)] = desc
                done += len(desc)
            if dataset is None:  # a traverse with no frames cannot reach here (index refuses it)
                raise ValueError(f"{features}: no images to encode")
            shapes[label] = dataset.shape
        keep = ("model", "network", "weights", "n_images", "images", "index_fingerprint")
        out.attrs.update({k: attrs[k] for k in keep if k in attrs})
        out.attrs.update(
            {
                "encoder": name,
                "conf": json.dumps(conf),
                "layers": json.dumps(list(labels)),
                "fitted_on": str(state_file) if fitted else "",
            }
        )
    logger.info("%s of %s: %s in %.2f s", name, features, shapes, time.perf_counter() - t0)
    return shapes


def cnn_rows(config: dict, model: str, specs: dict[str, EncoderSpec]) -> list[tuple[str, str]]:
    """Every (layer label, encoder) of a model's cnn rows: its layers with ``none``, then each
    encoder's labels."""
    from vprscale.deep.models import cnn_layers

    rows = [(layer, "none") for layer in cnn_layers(config, model)]
    for name, spec in specs.items():
        rows += [(label, name) for label in spec.layers.get(model, [])]
    return rows
