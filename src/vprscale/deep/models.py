"""The config's models: which architecture, where its weights come from, and how that is labelled.

A *model* is a named entry of the config's ``models`` section::

    models:
      amosnet:          {network: amosnet, train_on: synthetic_amos}
      amosnet_random:   {network: amosnet}                       # the random-init control
      fractal_caffenet: {network: caffenet, train_on: fractaldb} # formula-driven pre-training
      hybridnet:        {network: hybridnet, init_from: fractal_caffenet,
                         init_layers: [conv1, conv2, conv3, conv4, conv5], train_on: synthetic_amos}
      caffenet:         {network: caffenet, caffemodel: bvlc_reference_caffenet}

Its weights are, in this order: a ``caffemodel`` (a registry name from :data:`WEIGHT_FILES`,
downloaded into ``resources/weights/``, or a path), else the layers ``init_layers`` of another
model ``init_from`` over a seeded random initialisation, else the seeded random initialisation
alone; then, with ``train_on`` (a webcam archive, curated, or a fractal store), training.

Every model file is ``results/models/{model}/model.pt``; the ``weights`` column of the tables
says where its weights came from (:func:`weights_label`): ``random-init``,
``caffe:bvlc_reference_caffenet``, ``fractal-pretrain`` (trained on a fractal store),
``trained:synthetic_amos`` (trained from random on that archive), and ``+`` joins an
initialisation and a training, e.g. ``fractal-pretrain+trained:synthetic_amos`` — so an offline
stand-in is never passed off as real ImageNet weights. A training with another objective than
the paper's softmax says so: ``trained-supcon:synthetic_amos`` (``train.loss: supcon``); the
paper's models (named ``amosnet`` and ``hybridnet``) are refused any loss but the paper's.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vprscale.datasets.registry import Download
from vprscale.log import logger

# Published weights, by name (resources/weights/{name}.caffemodel). sha1 is the publisher's
# where it is known (BVLC's model zoo lists it); the others are logged when downloaded.
WEIGHT_FILES: dict[str, dict[str, Any]] = {
    "bvlc_reference_caffenet": {
        "network": "caffenet",
        "download": Download(
            "http://dl.caffe.berkeleyvision.org/bvlc_reference_caffenet.caffemodel",
            "bvlc_reference_caffenet.caffemodel",
        ),
        "sha1": "4c8d77deb20ea792f84eb5e6d0a11ca0a8660a46",
        "manual": "the BVLC reference CaffeNet from the Caffe model zoo "
        "(models/bvlc_reference_caffenet)",
    },
    "places205_alexnet": {
        "network": "placenet",
        "download": Download(
            "http://places.csail.mit.edu/model/placesCNN_upgraded.tar.gz",
            "placesCNN_upgraded.tar.gz",
        ),
        "member": "places205CNN_iter_300000_upgraded.caffemodel",
        "sha1": None,
        "manual": "the Places205-AlexNet of Zhou et al. (NIPS 2014), placesCNN_upgraded.tar.gz "
        "with places205CNN_iter_300000_upgraded.caffemodel",
    },
}


@dataclass(frozen=True)
class ModelSpec:
    """One ``models`` entry, resolved."""

    name: str
    network: str
    seed: int = 0
    input_size: int = 227
    init: str = "caffe"
    num_classes: int | None = None
    caffemodel: str | None = None
    init_from: str | None = None
    init_layers: tuple[str, ...] = ()
    train_on: str | None = None
    input_norm: str = "none"
    mean_file: str | None = None

    @property
    def trained(self) -> bool:
        return self.train_on is not None


def model_spec(name: str, conf: dict) -> ModelSpec:
    return ModelSpec(
        name=name,
        network=conf["network"],
        seed=int(conf.get("seed", 0)),
        input_size=int(conf.get("input_size", 227)),
        init=conf.get("init", "caffe"),
        num_classes=conf.get("num_classes"),
        caffemodel=conf.get("caffemodel"),
        init_from=conf.get("init_from"),
        init_layers=tuple(conf.get("init_layers") or ()),
        train_on=conf.get("train_on"),
        input_norm=conf.get("input_norm", "none"),
        mean_file=conf.get("mean_file"),
    )


def model_specs(config: dict) -> dict[str, ModelSpec]:
    return {name: model_spec(name, conf) for name, conf in config.get("models", {}).items()}


def caffemodel_path(value: str, resources: str | Path = "resources") -> Path:
    """A ``caffemodel`` value: a registry name (downloaded into resources/weights/) or a path."""
    if value in WEIGHT_FILES:
        return Path(resources) / "weights" / f"{value}.caffemodel"
    return Path(value)


def weights_label(config: dict, name: str, _seen: tuple[str, ...] = ()) -> str:
    """Where the weights of model ``name`` come from, for the ``weights`` column (see module)."""
    specs = model_specs(config)
    if name in _seen:
        raise ValueError(f"models.{name}: init_from forms a cycle ({' -> '.join((*_seen, name))})")
    spec = specs[name]
    if spec.caffemodel:
        base = f"caffe:{Path(spec.caffemodel).stem}"
    elif spec.init_from:
        base = weights_label(config, spec.init_from, (*_seen, name))
    else:
        base = "random-init"
    if not spec.train_on:
        return base
    fractal = spec.train_on in config.get("fractals", {})
    loss = train_loss(config, name)
    trained = "trained" if loss == "softmax" else f"trained-{loss}"
    step = (
        ("fractal-pretrain" + trained.removeprefix("trained"))
        if fractal
        else (f"{trained}:{spec.train_on}")
    )
    return step if base == "random-init" else f"{base}+{step}"


# the paper's models: their rows are the paper's recipe, so never another objective
PAPER_MODELS = ("amosnet", "hybridnet")


def train_loss(config: dict, name: str) -> str:
    """``train.loss`` of model ``name``: its ``models.<name>.train`` over the config's ``train``
    (the paper's ``softmax`` when neither sets it)."""
    model_train = (config.get("models", {}).get(name) or {}).get("train") or {}
    return str(model_train.get("loss", (config.get("train") or {}).get("loss", "softmax")))


def check_models(config: dict, subsets: set[str] | frozenset[str] = frozenset()) -> None:
    """Semantic checks of the ``models`` and ``cnn`` sections; raise ValueError naming the key.
    ``subsets``: the scaling study's subset stores, which models may be trained on too."""
    from vprscale.deep.nets import NETWORKS, network_layers
    from vprscale.deep.nets.preprocess import INPUT_NORMS

    specs = model_specs(config)
    stores = set(config.get("webcams", {})) | set(config.get("fractals", {})) | set(subsets)
    for name, spec in specs.items():
        key = f"models.{name}"
        if spec.network not in NETWORKS:
            raise ValueError(
                f"config key {key}.network: unknown network {spec.network!r}; expected one of "
                f"{', '.join(NETWORKS)}"
            )
        if spec.caffemodel and spec.init_from:
            raise ValueError(f"config key {key}: give caffemodel or init_from, not both")
        if spec.mean_file is not None and not Path(spec.mean_file).is_file():
            raise ValueError(
                f"config key {key}.mean_file: {spec.mean_file!r} is not an existing file (a "
                "(3, 256, 256) B, G, R .npy mean image or a .binaryproto mean file)"
            )
        if spec.input_norm not in INPUT_NORMS:
            raise ValueError(
                f"config key {key}.input_norm: {spec.input_norm!r}; expected one of "
                f"{', '.join(INPUT_NORMS)}"
            )
        if spec.caffemodel and spec.init != "caffe":
            raise ValueError(
                f"config key {key}.init: a caffemodel's weights expect Caffe's input (init: caffe)"
            )
        if spec.caffemodel and spec.caffemodel not in WEIGHT_FILES:
            if not Path(spec.caffemodel).is_file():
                raise ValueError(
                    f"config key {key}.caffemodel: {spec.caffemodel!r} is neither a known weight "
                    f"file ({', '.join(WEIGHT_FILES)}) nor an existing .caffemodel file"
                )
        if spec.init_from is not None:
            if spec.init_from not in specs:
                raise ValueError(
                    f"config key {key}.init_from: unknown model {spec.init_from!r}; expected one "
                    f"of {', '.join(specs)}"
                )
            if not spec.init_layers:
                raise ValueError(f"config key {key}.init_layers: name the layers to copy")
            if specs[spec.init_from].init != spec.init:
                raise ValueError(
                    f"config key {key}.init: {spec.init!r}, but init_from {spec.init_from!r} has "
                    f"{specs[spec.init_from].init!r}: copied layers need the same input scaling"
                )
            known = set(_all_layers(spec.network)) & set(_all_layers(specs[spec.init_from].network))
            bad = [layer for layer in spec.init_layers if layer not in known]
            if bad:
                raise ValueError(
                    f"config key {key}.init_layers: {', '.join(bad)} not in both {spec.network} "
                    f"and {specs[spec.init_from].network}"
                )
        if spec.train_on is not None and spec.train_on not in stores:
            raise ValueError(
                f"config key {key}.train_on: {spec.train_on!r} is neither a webcam archive "
                f"(webcams:) nor a fractal store (fractals:); expected one of "
                f"{', '.join(sorted(stores)) or '(none configured)'}"
            )
        if spec.train_on is not None and name in PAPER_MODELS:
            loss = train_loss(config, name)
            if loss != "softmax":
                raise ValueError(
                    f"config key {key}.train.loss: {loss!r}, but {name} is the paper's model, "
                    "trained with its softmax over places; give a model of another name (e.g. "
                    f"{name}_{loss}) the other loss, beside it"
                )
        weights_label(config, name)  # cycles
    cnn = config.get("cnn", {})
    for name in cnn.get("models") or []:
        if name not in specs:
            raise ValueError(
                f"config key cnn.models: unknown model {name!r}; expected one of "
                f"{', '.join(specs) or '(none configured)'}"
            )
    for name in cnn_models(config):
        layers = cnn.get("layers")
        if layers:
            available = network_layers(specs[name].network)
            missing = [x for x in layers if x not in available and x not in _PAPER_ALIASES]
            if missing:
                raise ValueError(
                    f"config key cnn.layers: {', '.join(missing)} not a layer of "
                    f"{specs[name].network} (model {name}); its layers: {', '.join(available)}"
                )


def seed_name(name: str, seed: int) -> str:
    """The model that :func:`expand_seeds` makes of control ``name`` for one more seed."""
    return f"{name}_seed{int(seed)}"


def expand_seeds(config: dict) -> dict[str, list[str]]:
    """Expand each random-init control with ``seeds: [s0, s1, ...]`` into one model per seed,
    in ``config["models"]`` (in place): ``name`` itself gets seed ``s0``, ``name_seed<s>`` each
    other seed (:func:`seed_name`), every other key the same; ``cnn.models`` and an encoder's
    ``models``, where they name the control, name them all. Returns ``{name: [its models]}``.

    Several seeds of one control measure what an untrained network of the architecture gets by
    chance, which one seed does not show (on the default run's held-out places, random-init
    AMOSNet's night AUC ranged 0.11-0.40 over seeds 0-9); the reader tables pool them
    (:mod:`vprscale.eval.pivot`). Only a control takes ``seeds`` (no ``train_on``,
    ``init_from`` or ``caffemodel``): ``ValueError`` names the key otherwise, and for a repeated
    seed or a generated name already in use."""
    models = config.get("models") or {}
    expanded: dict[str, list[str]] = {}
    out: dict = {}
    for name, conf in models.items():
        conf = conf or {}
        if conf.get("seeds") is None:
            out[name] = conf
            continue
        key = f"models.{name}.seeds"
        trained = [k for k in ("train_on", "init_from", "caffemodel") if conf.get(k)]
        if trained:
            raise ValueError(
                f"config key {key}: only a random-init control takes seeds, and {name!r} has "
                f"{', '.join(trained)}; a trained model's initialisation is its seed"
            )
        seeds = [int(s) for s in conf["seeds"]]
        if not seeds or len(set(seeds)) != len(seeds):
            raise ValueError(f"config key {key}: expected distinct seeds, got {seeds}")
        names = [name] + [seed_name(name, s) for s in seeds[1:]]
        for made in names[1:]:
            if made in models:
                raise ValueError(f"config key {key}: model {made!r} is already configured")
        base = {k: v for k, v in conf.items() if k != "seeds"}
        for made, seed in zip(names, seeds, strict=True):
            out[made] = {**copy.deepcopy(base), "seed": seed}
        expanded[name] = names
    if expanded:
        config["models"] = out
        lists = [config.get("cnn") or {}]
        lists += [e for e in (config.get("encoders") or {}).values() if isinstance(e, dict)]
        for entry in lists:
            if entry.get("models"):
                entry["models"] = [m for n in entry["models"] for m in expanded.get(n, [n])]
    return expanded


# The paper's "Conv6" column is fc6 for CaffeNet/PlaceNet, which have no conv6.
_PAPER_ALIASES = {"conv6": "fc6", "fc6": "conv6"}


def _all_layers(network: str) -> list[str]:
    from vprscale.deep.nets import get_network_spec
    from vprscale.deep.nets.alexnet import FC, Conv

    return [x.name for x in get_network_spec(network).layers if isinstance(x, Conv | FC)]


def layer_channels(config: dict, model: str, layer: str) -> int:
    """The channels (conv) or outputs (fc) of ``layer`` of a model's network."""
    from vprscale.deep.nets import get_network_spec

    network = model_specs(config)[model].network
    return next(
        x.out for x in get_network_spec(network).layers if getattr(x, "name", None) == layer
    )


def cnn_models(config: dict) -> list[str]:
    """The models whose features are extracted and matched (``cnn.models``, default all)."""
    names = config.get("cnn", {}).get("models")
    return list(names) if names else list(config.get("models", {}))


def cnn_layers(config: dict, model: str) -> list[str]:
    """The layers of ``model`` that are extracted and matched, in network order.

    ``cnn.layers`` (default: all of the network's, :func:`vprscale.deep.nets.network_layers`) is
    read
    through the paper's naming: ``conv6`` on CaffeNet/PlaceNet means ``fc6`` and vice versa.
    """
    from vprscale.deep.nets import network_layers

    available = network_layers(model_specs(config)[model].network)
    wanted = config.get("cnn", {}).get("layers")
    if not wanted:
        return available
    chosen = set()
    for layer in wanted:
        if layer in available:
            chosen.add(layer)
        elif _PAPER_ALIASES.get(layer) in available:
            chosen.add(_PAPER_ALIASES[layer])
    return [x for x in available if x in chosen]


# ---- model confs and files ---------------------------------------------------------------------
def model_conf(config: dict, name: str) -> dict:
    """What model ``name``'s initial weights depend on: the resolved ``models:`` entry, its name
    and its weights label (the conf of :func:`init_model`, and ``model`` of
    :func:`vprscale.deep.train.train_model`'s)."""
    spec = model_specs(config)[name]
    return {
        "model": name,
        "network": spec.network,
        "seed": spec.seed,
        "input_size": spec.input_size,
        "init": spec.init,
        "num_classes": spec.num_classes,
        "caffemodel": spec.caffemodel,
        "init_from": spec.init_from,
        "init_layers": list(spec.init_layers),
        "weights": weights_label(config, name),
        # only when set, so that the confs (and cached models) of the default front end stay
        **({"input_norm": spec.input_norm} if spec.input_norm != "none" else {}),
        **({"mean_file": spec.mean_file} if spec.mean_file else {}),
    }


def read_mean_file(path: str | Path) -> np.ndarray:
    """A mean image for the preprocessing: a ``.npy`` (3, 256, 256) or (1, 3, 256, 256) B, G, R
    array (the authors' ``amosnet_mean.npy``) or a Caffe ``.binaryproto`` mean file, as float32
    (3, 256, 256); ``ValueError`` naming the file and the shape found otherwise."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"mean file not found: {path}")
    if path.suffix == ".binaryproto":
        from vprscale.deep.nets.caffemodel import read_blobproto

        mean = np.asarray(read_blobproto(path))
    else:
        try:
            mean = np.load(path, allow_pickle=False)
        except ValueError as err:
            raise ValueError(f"{path}: not a NumPy .npy mean image ({err})") from None
    if mean.ndim == 4 and mean.shape[0] == 1:
        mean = mean[0]
    if mean.shape != (3, 256, 256) or not np.isfinite(mean).all():
        raise ValueError(
            f"{path}: a mean image must be a finite (3, 256, 256) B, G, R array, got shape "
            f"{mean.shape}"
        )
    return mean.astype(np.float32)


def model_meta(conf: dict, num_classes: int) -> dict:
    """The ``meta`` of a model file of the model ``conf`` (:func:`model_conf`) describes."""
    spec = model_spec(conf["model"], conf)
    return {
        "model": spec.name,
        "network": spec.network,
        "num_classes": int(num_classes),
        "input_size": spec.input_size,
        "input_scale": float(model_input_scale(spec)),
        "weights": conf["weights"],
        **({"input_norm": spec.input_norm} if spec.input_norm != "none" else {}),
    }


def model_input_scale(spec: ModelSpec) -> float:
    from vprscale.deep.nets.alexnet import PIXEL_STD

    return 1.0 / PIXEL_STD if spec.init == "kaiming" else 1.0


def load_model(path: str | Path):
    """The network of a model file and its meta (``network``, ``num_classes``, ``input_size``,
    ``input_scale``, ...).

    Reads the one model-file format (:func:`vprscale.deep.train.checkpoint.read_model_file`,
    written by :func:`init_model` and by training); refuses a file of another format, a meta that
    does not say what network it is, and a state dict that does not fit the architecture (naming
    the layer, both shapes and the file).
    """
    from vprscale.deep.nets import build_network, check_checkpoint_fits
    from vprscale.deep.train.checkpoint import read_model_file

    path = Path(path)
    state_dict, meta = read_model_file(path)
    for key in ("network", "num_classes", "input_size", "input_scale"):
        if meta.get(key) is None:
            raise ValueError(f"{path}: the model file does not say its {key}")
    model = build_network(
        meta["network"],
        num_classes=int(meta["num_classes"]),
        input_size=int(meta["input_size"]),
        init="none",  # every weight comes from the file: skip the random initialisation (~1 s)
        input_scale=float(meta["input_scale"]),
    )
    check_checkpoint_fits(model, state_dict, path)
    model.load_state_dict(state_dict)
    return model, meta


def initial_model(
    conf: dict,
    num_classes: int | None = None,
    init_file: str | Path | None = None,
    caffemodel: str | Path | None = None,
):
    """The model ``conf`` (:func:`model_conf`) describes, with its initial weights (see the
    module docstring), before any training.

    The random initialisation is seeded by ``conf["seed"]``; ``init_file`` is the model file of
    ``init_from`` (its ``init_layers`` are copied, shapes checked); ``caffemodel`` a
    ``.caffemodel`` loaded whole (for a trained model: every layer but fc8 when the class count
    differs).
    """
    import torch

    from vprscale.deep.nets import NETWORKS, build_network
    from vprscale.deep.nets.caffemodel import load_caffe_weights, read_caffemodel

    name = conf["model"]
    spec = model_spec(name, conf)
    n = num_classes or spec.num_classes or NETWORKS[spec.network].num_classes
    torch.manual_seed(spec.seed)
    model = build_network(spec.network, num_classes=n, input_size=spec.input_size, init=spec.init)
    if caffemodel is not None:
        blobs = read_caffemodel(caffemodel)
        layers = _caffe_layers(model, name, n, caffemodel, blobs)
        loaded = load_caffe_weights(model, caffemodel, layers=layers, blobs=blobs)
        logger.info("model %s: loaded %s from %s", name, ", ".join(loaded), caffemodel)
    elif init_file is not None:
        source, source_meta = load_model(init_file)
        own, theirs = dict(model.named_children()), dict(source.named_children())
        for where, layers in (("this model", own), (f"{init_file}", theirs)):
            unknown = [x for x in spec.init_layers if not _has_weights(layers.get(x))]
            if unknown:
                raise ValueError(
                    f"models.{name}.init_layers: {', '.join(unknown)} are not layers with "
                    f"weights of {where} (it has {', '.join(_weight_layers(layers))})"
                )
        for layer in spec.init_layers:
            a, b = own[layer].state_dict(), theirs[layer].state_dict()
            for key, value in b.items():
                if a[key].shape != value.shape:
                    raise ValueError(
                        f"models.{name}.init_layers: {layer}.{key} has shape "
                        f"{tuple(a[key].shape)} here but {tuple(value.shape)} in {init_file}"
                    )
            own[layer].load_state_dict(b)
        logger.info(
            "model %s: %s from %s (%s)",
            name,
            ", ".join(spec.init_layers),
            init_file,
            source_meta.get("weights", ""),
        )
    return model


def _has_weights(module) -> bool:
    return module is not None and getattr(module, "weight", None) is not None


def _weight_layers(children: dict) -> list[str]:
    return [k for k, m in children.items() if _has_weights(m)]


def _caffe_layers(model, name: str, num_classes: int, caffemodel, blobs: dict) -> list[str]:
    """Every conv and fc layer of ``model``, to be filled from ``caffemodel``, since its weights
    label (``caffe:<file>``) claims them all; fc8 is left out only when the file's has another
    class count (a model trained from these weights learns its own). Raises naming the layers
    the file lacks and the layers it has, instead of a model that is silently random-init."""
    from vprscale.deep.nets.caffemodel import CaffeModelError, blob_name

    layers = list(model.param_layers())
    fc8 = blob_name(model, "fc8", blobs)
    if fc8 and len(blobs[fc8]) > 1 and blobs[fc8][1].size != num_classes:  # bias = class count
        layers.remove("fc8")
    missing = [x for x in layers if blob_name(model, x, blobs) is None]
    if missing:
        raise CaffeModelError(
            f"models.{name}.caffemodel: {caffemodel} has no weights for {', '.join(missing)} "
            f"(the file's layers with weights: {', '.join(blobs) or 'none'}); its weights label "
            f"caffe:{Path(caffemodel).stem} claims every layer. To take only some layers of a "
            "published network, make a model of that network with this caffemodel and copy "
            "them with init_from and init_layers"
        )
    return layers


def mean_meta(mean_file: str | Path | None, name: str) -> dict:
    """``{"mean": (3, 256, 256) float32 tensor}`` of a model's ``mean_file`` for its model file's
    meta (the extraction subtracts it, cropped like the image), or ``{}``: the network's
    per-channel mean, the fallback."""
    if mean_file is None:
        return {}
    import torch

    mean = read_mean_file(mean_file)
    logger.info(
        "model %s: mean image %s (per-channel B, G, R %s)",
        name,
        mean_file,
        ", ".join(f"{v:.1f}" for v in mean.mean(axis=(1, 2))),
    )
    return {"mean": torch.from_numpy(mean)}


# ---- the rules ----------------------------------------------------------------------------------
def init_model(conf: dict, inputs: dict, output: str) -> dict:
    """Rule ``init_model``: the model file of a model that is not trained (a control, or
    published weights).

    ``conf``: :func:`model_conf` of the model (``model``, ``network``, ``seed``, ``input_size``,
    ``init``, ``num_classes``, ``caffemodel``, ``init_from``, ``init_layers``, ``weights``).
    ``inputs``: ``init`` (the model file of ``init_from``) or ``caffemodel`` (a .caffemodel), or
    neither. ``output``: ``results/models/<m>/model.pt``. Returns the file's meta.
    """
    from vprscale.deep.train.checkpoint import save_model

    model = initial_model(conf, None, inputs.get("init"), inputs.get("caffemodel"))
    # a control whose weights are its seed's alone is stored as its conf and their digest
    seeded = not inputs.get("init") and not inputs.get("caffemodel")
    n = model.fc8.out_features
    meta = {**model_meta(conf, n), **mean_meta(inputs.get("mean"), conf["model"])}
    logger.info(
        "model %s: %s, %d classes, weights %s", conf["model"], meta["network"], n, meta["weights"]
    )
    save_model(output, model, meta, seeded=conf if seeded else None)
    return meta


def download_weights(conf: dict, inputs: dict, output: str) -> Path:
    """Rule ``download_weights``: ``conf``: ``name`` (the ``weightfile`` wildcard, a
    :data:`WEIGHT_FILES` name); ``inputs``: none; ``output``:
    ``resources/weights/<name>.caffemodel`` (:func:`fetch_weights`)."""
    return fetch_weights(conf["name"], output)


def fetch_weights(name: str, output: str | Path) -> Path:
    """Fetch a published ``.caffemodel`` (:data:`WEIGHT_FILES`) into ``output``, checksummed."""
    import hashlib
    import shutil
    import tarfile

    from vprscale.datasets.download import fetch, move_aside

    entry = WEIGHT_FILES[name]
    output = Path(output)
    cache = output.parent / ".download"
    cache.mkdir(parents=True, exist_ok=True)
    archive = fetch(
        entry["download"], cache, "models.<name>.caffemodel (a local path)", entry["manual"]
    )
    member = entry.get("member")
    from vprscale.io import atomic_path

    with atomic_path(output) as tmp:
        if member:
            with tarfile.open(archive) as tf:
                found = [m for m in tf.getmembers() if Path(m.name).name == member]
                if not found:
                    raise ValueError(f"{archive}: no {member} in the archive")
                with tf.extractfile(found[0]) as src, open(tmp, "wb") as dst:
                    shutil.copyfileobj(src, dst)
        else:
            shutil.copyfile(archive, tmp)
        if entry.get("sha1"):
            digest = hashlib.sha1(Path(tmp).read_bytes()).hexdigest()
            if digest != entry["sha1"]:
                bad = move_aside(archive)
                raise ValueError(
                    f"{archive}: sha1 {digest}, expected {entry['sha1']}; moved it aside to {bad} "
                    f"(a rerun downloads it again). Fetch {entry['download'].url} by hand and "
                    f"place it at {archive}, or set models.<name>.caffemodel to a local copy"
                )
    return output
