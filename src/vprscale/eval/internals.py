"""Network internals (the paper's Figure 6, rule ``network_figure``): what a network's filters
respond to.

- ``filters.png``: conv1's filters as a mosaic (each filter min-max scaled on its own, B, G, R
  input channels shown as R, G, B).
- ``patches.png``: for a few filters of chosen conv layers (``filters_per_layer`` of each, the
  ones with the highest mean response over the pool), the ``k`` image patches that activate each
  most: the receptive field of the strongest unit, cropped from the network's input view of the
  image (resized and centre-cropped as for feature extraction, before the front end), at most
  one patch per image. The pool is the frames of one traverse (``images``: dataset and
  traverse, the first dataset's reference by default), at most ``max_images`` of them.

Receptive fields come from the layer list (:func:`receptive_fields`): Caffe's convolutions and
(ceil-mode) poolings, each unit's field centred at ``start + i * jump`` with side ``size``.
"""

from __future__ import annotations

import math

import numpy as np

from vprscale.eval.style import subplots
from vprscale.io import atomic_path

GREY_FRONT_ENDS = ("lcn", "histeq")  # front ends whose output is one grey image in 3 channels


def receptive_fields(model) -> dict[str, tuple[int, int, float]]:
    """``{layer: (size, jump, start)}`` after every conv and pool layer of an AlexNetStyle
    network: a unit at index i of that layer's map sees input pixels centred at
    ``start + i * jump``, ``size`` wide."""
    from vprscale.deep.nets.alexnet import Conv, Pool

    size, jump, start = 1, 1, 0.0
    out = {}
    for name, spec in model.layer_specs.items():
        if isinstance(spec, Conv | Pool):
            pad = spec.pad if isinstance(spec, Conv) else 0
            start += ((spec.kernel - 1) / 2 - pad) * jump
            size += (spec.kernel - 1) * jump
            jump *= spec.stride
            out[name] = (size, jump, start)
    return out


def filter_mosaic(weights: np.ndarray) -> np.ndarray:
    """(F, 3, k, k) conv1 weights (B, G, R inputs) -> an RGB mosaic image in [0, 1]."""
    f, _, k, _ = weights.shape
    cols = math.ceil(math.sqrt(f))
    rows = math.ceil(f / cols)
    mosaic = np.ones((rows * (k + 1) + 1, cols * (k + 1) + 1, 3), np.float32)
    for i in range(f):
        w = weights[i][::-1].transpose(1, 2, 0)  # BGR -> RGB, (k, k, 3)
        lo, hi = float(w.min()), float(w.max())
        w = (w - lo) / (hi - lo) if hi > lo else np.full_like(w, 0.5)
        r, c = divmod(i, cols)
        mosaic[1 + r * (k + 1) : 1 + r * (k + 1) + k, 1 + c * (k + 1) : 1 + c * (k + 1) + k] = w
    return mosaic


def top_patches(
    acts: np.ndarray, views: list[np.ndarray], field: tuple[int, int, float], filters, k: int
) -> dict[int, list[tuple[float, np.ndarray]]]:
    """For each filter of ``filters``: the ``k`` strongest (activation, patch) over the images,
    one per image. ``acts`` (N, C, H, W) of one layer; ``views`` the N input views (s, s, 3)."""
    size, jump, start = field
    out = {}
    n, _, _, w = acts.shape
    for f in filters:
        flat = acts[:, f].reshape(n, -1)
        where = flat.argmax(axis=1)
        best = flat[np.arange(n), where]
        patches = []
        for i in np.argsort(-best, kind="stable")[:k]:
            y, x = divmod(int(where[i]), w)
            cy, cx = start + y * jump, start + x * jump
            side = views[i].shape[0]
            y0, x0 = int(round(cy - (size - 1) / 2)), int(round(cx - (size - 1) / 2))
            y0c, x0c = max(0, y0), max(0, x0)
            y1, x1 = min(side, y0 + size), min(side, x0 + size)
            patches.append((float(best[i]), views[i][y0c:y1, x0c:x1]))
        out[int(f)] = patches
    return out


def network_figure(conf: dict, inputs: dict, output: dict, threads: int = 1) -> dict:
    """Rule ``network_figure``: ``conf``: ``model``, ``layers``, ``filters_per_layer``, ``k``,
    ``max_images``; ``inputs``: ``model`` (model file) and ``index`` (the pool's traverse index);
    ``output``: ``filters`` and ``patches`` (PNG). Returns the patches' activations per layer and
    filter."""
    import torch

    from vprscale.datasets.index import load_index
    from vprscale.deep import nets
    from vprscale.deep.extract import mean_for
    from vprscale.deep.models import load_model
    from vprscale.deep.nets.preprocess import preprocess_batch, resize_for, resize_for_caffe
    from vprscale.io import read_image

    # process-wide, but set to the rule's threads as every in-process torch stage does
    torch.set_num_threads(max(1, threads))
    model, meta = load_model(inputs["model"])
    model.eval()
    name = conf["model"]
    size = int(meta["input_size"])
    resize = resize_for(size)
    paths = load_index(inputs["index"]).verify()[: int(conf["max_images"])]
    images = [read_image(p) for p in paths]
    offset = (resize - size) // 2
    views = [
        resize_for_caffe(im, resize)[offset : offset + size, offset : offset + size]
        for im in images
    ]
    layers = [layer for layer in conf["layers"] if layer in model.layer_specs]
    fields = receptive_fields(model)
    acts: dict[str, list[np.ndarray]] = {layer: [] for layer in layers}
    mean = mean_for(meta, resize)
    for startb in range(0, len(images), 50):
        batch = preprocess_batch(
            images[startb : startb + 50],
            meta["network"],
            input_size=size,
            mean=mean,
            resize=resize,
            norm=meta.get("input_norm", "none"),
        )
        with torch.inference_mode():
            feats = nets.extract_features(model, batch, layers)
        for layer in layers:
            acts[layer].append(feats[layer].float().numpy())

    weights = model.conv1.weight.detach().float().numpy()
    grey = meta.get("input_norm", "none") in GREY_FRONT_ENDS
    if grey:  # the three input channels are one grey image: a filter's response is their sum
        weights = np.repeat(weights.sum(axis=1, keepdims=True), 3, axis=1)
    fig, ax = subplots(figsize=(5, 5), dpi=120)
    ax.imshow(filter_mosaic(weights), interpolation="nearest")
    ax.axis("off")
    ax.set_title(
        f"{name} ({meta['network']}, {meta.get('weights', '')}): conv1 filters "
        f"{weights.shape[2]}x{weights.shape[3]}",
        fontsize=8,
    )
    fig.tight_layout()
    with atomic_path(output["filters"]) as tmp:
        fig.savefig(tmp, format="png")

    k, per_layer = int(conf["k"]), int(conf["filters_per_layer"])
    result: dict[str, dict[int, list[float]]] = {}
    maps = {layer: np.concatenate(chunks) for layer, chunks in acts.items()}  # (N, C, H, W) each
    patches_of = {
        layer: top_patches(maps[layer], views, fields[layer], _strongest(maps[layer], per_layer), k)
        for layer in layers
    }
    rows = [(layer, f) for layer in layers for f in patches_of[layer]]
    fig, axes = subplots(
        max(len(rows), 1), k, figsize=(0.9 * k, 0.95 * max(len(rows), 1)), dpi=110, squeeze=False
    )
    for r, (layer, f) in enumerate(rows):
        patches = patches_of[layer][f]
        result.setdefault(layer, {})[f] = [v for v, _ in patches]
        for c in range(k):
            ax = axes[r][c]
            ax.set_xticks([])
            ax.set_yticks([])
            if c < len(patches):
                ax.imshow(patches[c][1], interpolation="nearest")
            if c == 0:
                ax.set_ylabel(f"{layer}\n#{f}", fontsize=6, rotation=0, ha="right", va="center")
    fig.suptitle(
        f"{name}: the {k} image patches that activate each filter most "
        f"({len(images)} images; receptive fields)",
        fontsize=7,
    )
    fig.tight_layout(rect=(0.04, 0, 1, 0.97))
    with atomic_path(output["patches"]) as tmp:
        fig.savefig(tmp, format="png")
    return result


def _strongest(a: np.ndarray, n: int) -> list[int]:
    """The ``n`` filters of a layer's maps ``a`` (N, C, H, W) with the highest mean (over
    images) peak response."""
    peak = a.reshape(a.shape[0], a.shape[1], -1).max(axis=2).mean(axis=0)
    return [int(i) for i in np.argsort(-peak, kind="stable")[:n]]
