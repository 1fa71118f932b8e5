"""Cross-convolutional-layer pooling (Liu, Shen & van den Hengel, CVPR 2015): ``crosslayer``.

For a layer label ``convT+convU`` (the paper: conv5+conv6 of AMOSNet/HybridNet, both 13 x 13):

1. *Local features* of layer T: at every interior location ``(y, x)`` (``1 <= y < H-1``, the same
   for x: a 3 x 3 neighbourhood has no padding) the activations of the 3 x 3 neighbourhood are
   concatenated, offset-major then channel (``9 C_T`` values).
2. They are centred and reduced by a PCA to ``pca_dim`` dimensions. The PCA is **fitted on the
   reference traverse only** (:func:`fit`, its own cached stage, ``results/encoders/...``), never
   on queries; ``pca_samples`` caps the local features it reads (an even, seeded subsample of
   locations per image).
3. *Pooling*: each channel ``k`` of layer U, at the same locations, weights the local features:
   ``P_k = sum_(y,x) a_k(y, x) f(y, x)`` (Liu et al.'s Eq. 3), one batched GEMM per chunk
   ``(C_U, L) @ (L, pca_dim)``. The descriptor is ``[P_1, ..., P_CU]``: ``C_U x pca_dim`` values.
4. Normalisation: power normalisation (signed square root) then L2 (``normalise: power_l2``), as
   Liu et al. do; compared with cosine similarity.

The layers must have the same spatial size; a layer pair that does not is refused naming both
shapes.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence

import numpy as np

from vprscale.encoders import (
    NORMALISE,
    check_choice,
    check_int,
    check_maps,
    normalise,
    register_encoder,
)
from vprscale.encoders.pca import StreamingPCA, project


def local_features(x: np.ndarray) -> np.ndarray:
    """``(n, C, H, W)`` -> ``(n, (H-2)(W-2), 9 C)``: 3 x 3 neighbourhoods at interior locations."""
    n, c, h, w = x.shape
    if h < 3 or w < 3:
        raise ValueError(f"cross-layer pooling needs maps of at least 3 x 3, got {h} x {w}")
    shifts = [x[:, :, dy : dy + h - 2, dx : dx + w - 2] for dy in range(3) for dx in range(3)]
    stacked = np.stack(shifts, axis=1)  # (n, 9, C, H-2, W-2)
    return stacked.reshape(n, 9 * c, (h - 2) * (w - 2)).transpose(0, 2, 1)


def interior(x: np.ndarray) -> np.ndarray:
    """``(n, C, H, W)`` -> ``(n, C, (H-2)(W-2))``: the activations at the interior locations."""
    n, c, h, w = x.shape
    return x[:, :, 1 : h - 1, 1 : w - 1].reshape(n, c, (h - 2) * (w - 2))


def _check_pair(maps: Sequence[np.ndarray]) -> None:
    check_maps(maps, 2, "crosslayer")
    if maps[0].shape[2:] != maps[1].shape[2:] or len(maps[0]) != len(maps[1]):
        raise ValueError(
            f"cross-layer pooling needs two layers of the same spatial size; got maps of shape "
            f"{maps[0].shape[1:]} and {maps[1].shape[1:]}"
        )


_BLOCK = 32  # images per block of local features (9 x the maps' size)


def _fit_block(pca, maps: np.ndarray, index: int, n_images: int, conf: dict):
    feats = local_features(maps)
    n_loc = feats.shape[1]
    if pca is None:
        pca = StreamingPCA(feats.shape[2])
    if conf["pca_samples"] > 0 and n_images > 0:
        per_image = min(n_loc, -(-int(conf["pca_samples"]) // n_images))
        rows = []
        for f in feats:
            rng = np.random.default_rng([int(conf["seed"]), index])
            rows.append(f[np.sort(rng.choice(n_loc, per_image, replace=False))])
            index += 1
        pca.update(np.concatenate(rows))
    else:
        pca.update(feats.reshape(-1, feats.shape[2]))
        index += len(feats)
    return pca, index


def fit(chunks: Callable[[], Iterator[Sequence[np.ndarray]]], conf: dict) -> dict:
    """PCA of layer T's local features over the reference traverse's images.

    With ``pca_samples > 0`` each image contributes ``ceil(pca_samples / n_images)`` of its
    locations (all of them if it has fewer), drawn from a generator seeded by (``seed``, image
    index), so the sample does not depend on the chunking.
    """
    n_images = int(getattr(chunks, "n_images", 0))
    pca = None
    index = 0
    for chunk in chunks():
        _check_pair(chunk)
        for start in range(0, len(chunk[0]), _BLOCK):
            block = chunk[0][start : start + _BLOCK].astype(np.float32, copy=False)
            pca, index = _fit_block(pca, block, index, n_images, conf)
    if pca is None:
        raise ValueError("crosslayer: the reference traverse has no images to fit the PCA on")
    return pca.result(int(conf["pca_dim"]), whiten=bool(conf["whiten"]), what="crosslayer pca_dim")


def _last_two(convs: list[str]) -> list[str]:
    return [f"{convs[-2]}+{convs[-1]}"] if len(convs) >= 2 else []


def _check_crosslayer(conf: dict, channels: list[int]) -> None:
    dims = 9 * channels[0]  # a 3 x 3 neighbourhood of the first layer's maps
    check_int(conf, "pca_dim", 1, dims, f", the {dims} dimensions of a 3 x 3 neighbourhood")
    check_int(conf, "pca_samples", conf["pca_dim"])
    check_choice(conf, "normalise", NORMALISE)


@register_encoder(
    "crosslayer",
    default_conf={
        "pca_dim": 32,
        "pca_samples": 20000,
        "whiten": False,
        "seed": 0,
        "normalise": "power_l2",
        "metric": "cosine",
    },
    fit=fit,
    default_layers=_last_two,
    check=_check_crosslayer,
)
def crosslayer(maps: Sequence[np.ndarray], conf: dict, state: dict | None = None) -> np.ndarray:
    _check_pair(maps)
    if state is None:
        raise ValueError("crosslayer needs its fitted PCA (the fit stage's output)")
    n = len(maps[0])
    out = None
    for start in range(0, n, _BLOCK):  # the local features are 9x a chunk's maps: bound them
        a = maps[0][start : start + _BLOCK].astype(np.float32, copy=False)
        local = project(local_features(a), state)  # (b, L, d)
        weights = interior(maps[1][start : start + _BLOCK].astype(np.float32, copy=False))
        pooled = np.matmul(weights, local)  # (b, C_U, d): one batched GEMM
        if out is None:
            out = np.empty((n, pooled.shape[1] * pooled.shape[2]), dtype=np.float32)
        out[start : start + len(pooled)] = pooled.reshape(len(pooled), -1)
    return normalise(out, conf["normalise"])
