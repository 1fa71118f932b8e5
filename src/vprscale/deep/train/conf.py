"""The training conf: :data:`DEFAULT_TRAIN_CONF` (the paper's recipe), :func:`merge_conf`, and the
keys a resumed run must share with its checkpoint (:data:`RESULT_KEYS`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import torch

from vprscale.defaults import as_float, as_int, merge_defaults

DEFAULT_TRAIN_CONF: dict[str, Any] = {
    # Seed of the data order, the augmentations and the RNGs (dropout); python, numpy and torch
    # are seeded with seed + rank at the start. Build the model after seed_everything(seed) for
    # initial weights that the seed determines too.
    "seed": 0,
    # Total SGD iterations (the paper: 120k).
    "iterations": 120_000,
    # Global batch size over all ranks (the paper: 50); split across DDP ranks.
    "batch_size": 50,
    # Base learning rate (the paper: 0.01).
    "lr": 0.01,
    # Iterations between lr divisions by 1/gamma (the paper: every 60k).
    "lr_step": 60_000,
    # Factor applied to the lr every lr_step iterations (the paper: 0.1).
    "gamma": 0.1,
    # SGD momentum (the paper: 0.9).
    "momentum": 0.9,
    # L2 weight decay (the paper: 0.005).
    "weight_decay": 0.005,
    # Multiplier of the lr for biases (1-d parameters): Caffe CaffeNet's lr_mult 2.
    "bias_lr_mult": 2.0,
    # Multiplier of the weight decay for biases: Caffe CaffeNet's decay_mult 0.
    "bias_decay_mult": 0.0,
    # Iterations between validation passes and history rows; one "epoch" is this many iterations.
    "val_every": 2000,
    # Iterations between checkpoints (a checkpoint is also written at the end).
    "checkpoint_every": 2000,
    # Mixed precision (CUDA only; ignored with a warning on CPU).
    "amp": False,
    # Autocast dtype when amp is on: "bfloat16" (no loss scaling) or "float16" (GradScaler).
    "amp_dtype": "bfloat16",
    # Model and batches in channels-last memory format (faster convolutions on tensor cores).
    "channels_last": False,
    # CUDA only: cudnn.deterministic and no cudnn.benchmark (reproducible); false = autotuned.
    "deterministic": True,
    # Photometric augmentation of training images (not in the paper; 0 = off): random gamma
    # exp(U(-gamma, gamma)), contrast 1 + U(-c, c), brightness U(-b, b) x 255 and per-channel
    # gains 1 + U(-colour, colour), drawn per sample before the model's input_norm front end;
    # also saturation (1 + U(-s, s), in [0, 1]) and greyscale (a probability), which the merged
    # conf holds only when set.
    "photometric": {"gamma": 0.0, "contrast": 0.0, "brightness": 0.0, "colour": 0.0},
    # The layer whose held-out place recognition goes into history.csv (every layer's goes into
    # places.csv), when the run has held-out places (vprscale.deep.train.places).
    "place_layer": "conv5",
    # Which weights model.pt keeps: "last" (the paper: those of the final iteration) or
    # "places": those of the validation pass with the highest mean held-out AUC at place_layer
    # over select_conditions (every held-out condition when empty). Iteration 0 (the initial
    # weights, the random-init control) is never selected. "places" needs held-out places.
    "select": "last",
    "select_conditions": [],
    # The objective: "softmax" (the paper's: fc8 logits, cross-entropy over the store's cameras)
    # or "supcon" (not the paper's, for a model of its own name: the supervised contrastive loss
    # over conv place descriptors, vprscale.deep.train.losses), with its settings: temperature,
    # images of each camera in a batch (batch_size must be a multiple), and the conv layer whose
    # pyramid-pooled descriptor it trains (the layers after it keep their initial weights).
    "loss": "softmax",
    "supcon": {"temperature": 0.1, "images_per_place": 2, "layer": "conv5", "batch_by": "place"},
}

# Keys a resumed run must share with its checkpoint (they change the weights or the history).
RESULT_KEYS = (
    "seed",
    "batch_size",
    "lr",
    "lr_step",
    "gamma",
    "momentum",
    "weight_decay",
    "bias_lr_mult",
    "bias_decay_mult",
    "val_every",
    "amp",
    "amp_dtype",
    "photometric",
    "select",
    "select_conditions",
    "loss",
    "supcon",
)
SELECT_MODES = ("last", "places")
PHOTOMETRIC_KEYS = ("gamma", "contrast", "brightness", "colour")
# set only when non-zero in the merged conf, so that every conf written before they existed (and
# its cached models' params) stays as it was
PHOTOMETRIC_EXTRA_KEYS = ("saturation", "greyscale")
SUPCON_KEYS = ("temperature", "images_per_place", "layer", "batch_by")
# how a supcon batch draws its places: "place" (any cameras) or "world" (the cameras of as few
# streets as fill it, so that each place's negatives include its neighbours on its street)
SUPCON_BATCH_BY = ("place", "world")


def world_batches(conf: Mapping[str, Any]) -> bool:
    """Whether a merged train conf draws its supcon batches street by street."""
    return conf["loss"] == "supcon" and conf["supcon"]["batch_by"] == "world"


AMP_DTYPES = {"bfloat16": torch.bfloat16, "float16": torch.float16}


def merge_conf(conf: Mapping[str, Any] | None = None) -> dict:
    """``DEFAULT_TRAIN_CONF`` with ``conf`` over it, validated (``ValueError`` naming the key)."""
    c = merge_defaults(DEFAULT_TRAIN_CONF, conf, "train")
    for key, minimum in (
        ("seed", 0),
        ("iterations", 1),
        ("batch_size", 1),
        ("lr_step", 1),
        ("val_every", 1),
        ("checkpoint_every", 1),
    ):
        c[key] = as_int(c[key], f"train.{key}", minimum)
    for key in ("lr", "gamma", "momentum", "weight_decay", "bias_lr_mult", "bias_decay_mult"):
        c[key] = as_float(c[key], f"train.{key}")
        if not math.isfinite(c[key]):
            raise ValueError(f"train.{key} must be finite, got {c[key]!r}")
    if c["lr"] <= 0:
        raise ValueError(f"train.lr must be positive, got {c['lr']!r}")
    if c["gamma"] <= 0:
        raise ValueError(f"train.gamma must be positive, got {c['gamma']!r}")
    if not 0 <= c["momentum"] < 1:
        raise ValueError(f"train.momentum must be in [0, 1), got {c['momentum']!r}")
    for key in ("weight_decay", "bias_lr_mult", "bias_decay_mult"):
        if c[key] < 0:
            raise ValueError(f"train.{key} must be at least 0, got {c[key]!r}")
    for key in ("amp", "channels_last", "deterministic"):
        if not isinstance(c[key], bool):
            raise ValueError(f"train.{key} must be true or false, got {c[key]!r}")
    if c["amp_dtype"] not in AMP_DTYPES:
        raise ValueError(
            f"train.amp_dtype must be one of {', '.join(AMP_DTYPES)}, got {c['amp_dtype']!r}"
        )
    photometric = _sub_mapping(c, "photometric", PHOTOMETRIC_KEYS + PHOTOMETRIC_EXTRA_KEYS)
    merged = {}
    for key in PHOTOMETRIC_KEYS + PHOTOMETRIC_EXTRA_KEYS:
        value = as_float(photometric.get(key, 0.0), f"train.photometric.{key}")
        closed = key in PHOTOMETRIC_EXTRA_KEYS  # saturation 1 = up to grey; greyscale 1 = all
        if not (0.0 <= value <= 1.0 if closed else 0.0 <= value < 1.0):
            bounds = "[0, 1]" if closed else "[0, 1)"
            raise ValueError(f"train.photometric.{key} must lie in {bounds}, got {value!r}")
        if key in PHOTOMETRIC_KEYS or value:
            merged[key] = value
    c["photometric"] = merged
    if not isinstance(c["place_layer"], str) or not c["place_layer"]:
        raise ValueError(f"train.place_layer must be a layer name, got {c['place_layer']!r}")
    if c["select"] not in SELECT_MODES:
        raise ValueError(
            f"train.select must be one of {', '.join(SELECT_MODES)}, got {c['select']!r}"
        )
    conditions = c["select_conditions"]
    if not isinstance(conditions, list | tuple) or not all(
        isinstance(x, str) and x for x in conditions
    ):
        raise ValueError(
            f"train.select_conditions must be a list of held-out condition names, got "
            f"{conditions!r}"
        )
    c["select_conditions"] = list(conditions)
    c["supcon"] = _supcon_conf(c)
    return c


def _sub_mapping(c: Mapping[str, Any], key: str, known: tuple[str, ...]) -> Mapping[str, Any]:
    """``c[key]``, checked to be a mapping of keys among ``known`` (ValueError naming them)."""
    value = c[key]
    if not isinstance(value, Mapping):
        raise ValueError(f"train.{key} must be a mapping, got {value!r}")
    unknown = sorted(set(value) - set(known))
    if unknown:
        raise ValueError(
            f"train.{key}: unknown key {', '.join(unknown)} (expected {', '.join(known)})"
        )
    return value


def _supcon_conf(c: Mapping[str, Any]) -> dict:
    from vprscale.deep.train.losses import LOSSES

    if c["loss"] not in LOSSES:
        raise ValueError(f"train.loss must be one of {', '.join(LOSSES)}, got {c['loss']!r}")
    sc = _sub_mapping(c, "supcon", SUPCON_KEYS)
    merged = {**DEFAULT_TRAIN_CONF["supcon"], **sc}
    merged["temperature"] = as_float(merged["temperature"], "train.supcon.temperature")
    if not (math.isfinite(merged["temperature"]) and merged["temperature"] > 0):
        raise ValueError(
            f"train.supcon.temperature must be positive, got {merged['temperature']!r}"
        )
    k = merged["images_per_place"] = as_int(
        merged["images_per_place"], "train.supcon.images_per_place", 2
    )
    if not isinstance(merged["layer"], str) or not merged["layer"]:
        raise ValueError(f"train.supcon.layer must be a layer name, got {merged['layer']!r}")
    if merged["batch_by"] not in SUPCON_BATCH_BY:
        raise ValueError(
            f"train.supcon.batch_by must be one of {', '.join(SUPCON_BATCH_BY)}, got "
            f"{merged['batch_by']!r}"
        )
    if c["loss"] == "supcon" and c["batch_size"] % k:
        raise ValueError(
            f"train.batch_size {c['batch_size']} must be a multiple of "
            f"train.supcon.images_per_place {k} (a batch holds whole places)"
        )
    return merged


def resume_conflicts(saved: Mapping[str, Any], conf: Mapping[str, Any]) -> list[str]:
    """The ``RESULT_KEYS`` in which a checkpoint's conf differs from ``conf``."""
    return [k for k in RESULT_KEYS if saved.get(k, DEFAULT_TRAIN_CONF[k]) != conf[k]]
