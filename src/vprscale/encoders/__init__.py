"""Encoders: cached CNN layer activations -> one descriptor per image (the paper's Section III-B).

An encoder is a function registered by name with a default conf (hloc's pattern)::

    from vprscale.encoders import register_encoder

    @register_encoder("toy", default_conf={"bins": 4, "metric": "cosine"})
    def toy(maps, conf, state):
        (x,) = maps                              # (n, C, H, W) float32, one array per source layer
        return x.mean(axis=(2, 3))               # (n, D) float32

``maps`` holds one chunk of images of every *source layer* of the row's layer label, in label
order: a label is one layer (``conv5``) or several joined by ``+`` (``conv5+conv6``, the
cross-layer pooling of conv5's local features with conv6's channels). ``state`` is what the
encoder's optional ``fit`` function learnt from the reference traverse (``None`` for encoders
without one). An encoder never sees query images when it is fitted: the workflow passes the
pair's reference traverse only.

Built-in encoders (names as in ``auc.csv``): ``multiscale``, ``holistic`` and ``crosslayer``
(:mod:`vprscale.encoders.pooling`, :mod:`vprscale.encoders.crosslayer`); ``none`` (a layer's
flattened activations) is the cnn method itself and is not an encoder here.

Every encoder's conf has ``metric`` (cosine, l2 or l1: how its descriptors are compared). The
workflow reads the config's ``encoders:`` section through
:func:`vprscale.encoders.encode.encoder_specs`.
"""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

EncodeFn = Callable[[Sequence[np.ndarray], dict, dict | None], np.ndarray]
FitFn = Callable[[Callable[[], Iterator[Sequence[np.ndarray]]], dict], dict]

METRICS = ("cosine", "l2", "l1")


def _every_conv(convs: list[str]) -> list[str]:
    return list(convs)


@dataclass(frozen=True)
class Encoder:
    """A registered encoder.

    Attributes:
        name: the ``encoder`` column of the tables.
        encode: ``(maps, conf, state) -> (n, D)`` float32 descriptors of one chunk of images.
        default_conf: every conf key with its default (unknown keys in the config are refused).
        fit: optional ``(chunks, conf) -> state`` (a dict of arrays), fitted on the reference
            traverse; ``chunks()`` returns a fresh iterator over the reference's chunks, so that a
            fit can pass over the data more than once.
        needs_fit: ``conf -> bool``, whether this conf uses :attr:`fit` (default: whenever there
            is a fit function).
        default_layers: ``conv layers of a model -> layer labels`` the encoder runs on when the
            config names none (default: every conv layer).
        check: optional ``(conf, channels) -> None`` that raises ``ValueError`` for a conf the
            encoder cannot run with; ``channels`` are the channel counts of a label's source
            layers on one model. The plan calls it for every model and label before the first
            job, so that a bad setting stops there, naming the config key.
    """

    name: str
    encode: EncodeFn
    default_conf: dict
    fit: FitFn | None = None
    needs_fit: Callable[[dict], bool] | None = None
    default_layers: Callable[[list[str]], list[str]] = field(default=_every_conv)
    check: Callable[[dict, list[int]], None] | None = None

    def fitted(self, conf: dict) -> bool:
        if self.fit is None:
            return False
        return True if self.needs_fit is None else bool(self.needs_fit(conf))


_REGISTRY: dict[str, Encoder] = {}
RESERVED = ("none",)


def register_encoder(
    name: str,
    default_conf: dict | None = None,
    fit: FitFn | None = None,
    needs_fit: Callable[[dict], bool] | None = None,
    default_layers: Callable[[list[str]], list[str]] | None = None,
    check: Callable[[dict, list[int]], None] | None = None,
) -> Callable[[EncodeFn], EncodeFn]:
    """Register ``fn`` as encoder ``name`` (a decorator); registering a name again replaces it."""
    if not isinstance(name, str) or not name.replace("_", "").isalnum():
        raise ValueError(f"encoder name must be letters, digits and '_'; got {name!r}")
    if name in RESERVED:
        raise ValueError(f"encoder name {name!r} is reserved (the cnn method's flattened layer)")
    conf = {"metric": "cosine", **(default_conf or {})}
    if conf["metric"] not in METRICS:
        raise ValueError(
            f"encoder {name!r}: metric must be one of {METRICS}, got {conf['metric']!r}"
        )

    def wrap(fn: EncodeFn) -> EncodeFn:
        kwargs = {} if default_layers is None else {"default_layers": default_layers}
        _REGISTRY[name] = Encoder(name, fn, conf, fit, needs_fit, check=check, **kwargs)
        return fn

    return wrap


def load_plugin(path: str | Path) -> None:
    """Import a Python file that registers encoders (config ``encoders.<name>.plugin``)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"encoder plugin file not found: {path}")
    module_name = f"vprscale_encoder_plugin_{path.stem}_{abs(hash(str(path.resolve())))}"
    if module_name in sys.modules:
        return
    spec = importlib.util.spec_from_file_location(module_name, path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot import encoder plugin {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    try:
        spec.loader.exec_module(module)
    except Exception:
        del sys.modules[module_name]
        raise


def get_encoder(name: str) -> Encoder:
    """The registered encoder ``name``; a ``KeyError`` lists the registered ones."""
    _load_builtins()
    if name not in _REGISTRY:
        raise KeyError(
            f"no encoder {name!r}; registered: {', '.join(sorted(_REGISTRY))} (an encoder of "
            "your own is registered by its plugin file: encoders.<name>.plugin in the config)"
        )
    return _REGISTRY[name]


def registered() -> list[str]:
    _load_builtins()
    return sorted(_REGISTRY)


def source_layers(label: str) -> list[str]:
    """The feature layers a layer label reads: ``conv5`` -> [conv5], ``conv5+conv6`` -> both."""
    parts = label.split("+")
    if not all(parts):
        raise ValueError(f"bad layer label {label!r}: expected e.g. conv5 or conv5+conv6")
    return parts


NORMALISE = ("none", "l2", "power_l2")


def check_int(conf: dict, key: str, minimum: int, maximum: int | None = None, why: str = ""):
    """Raise ``ValueError`` naming ``key`` unless ``conf[key]`` is an int in the range."""
    value = conf[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{key} must be an integer >= {minimum}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{key} {value} is more than {maximum}{why}")


def check_choice(conf: dict, key: str, choices: Sequence[str]) -> None:
    if conf[key] not in choices:
        raise ValueError(f"{key} must be one of {', '.join(choices)}, got {conf[key]!r}")


def normalise(x: np.ndarray, how: str) -> np.ndarray:
    """Row-wise ``none``, ``l2`` or ``power_l2`` (signed square root, then L2); zero rows stay 0."""
    if how == "none":
        return x
    if how == "power_l2":
        x = np.sign(x) * np.sqrt(np.abs(x))
    elif how != "l2":
        raise ValueError(f"normalise must be none, l2 or power_l2; got {how!r}")
    norm = np.linalg.norm(x, axis=1, keepdims=True)
    return (x / np.where(norm > 0, norm, 1.0)).astype(np.float32, copy=False)


def _load_builtins() -> None:
    from vprscale.encoders import crosslayer, pooling  # noqa: F401  (they register themselves)


def check_maps(maps: Sequence[np.ndarray], n: int, name: str) -> None:
    """Raise when an encoder gets other than ``n`` conv maps ``(N, C, H, W)``."""
    if len(maps) != n:
        raise ValueError(f"encoder {name!r} reads {n} layer(s) per label, got {len(maps)}")
    for m in maps:
        if m.ndim != 4:
            raise ValueError(
                f"encoder {name!r} needs conv maps (N, C, H, W), got an array of shape {m.shape}"
            )


def as_state(arrays: dict[str, Any]) -> dict[str, np.ndarray]:
    return {k: np.asarray(v) for k, v in arrays.items()}
