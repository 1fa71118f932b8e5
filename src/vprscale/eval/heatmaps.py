"""Feature heat maps (the paper's Figure 1b, rule ``heatmap_figure``): where on the image each
network's chosen conv layer responds, for a few query/reference pairs of one pair of traverses.

Cases: ``figures.heatmaps.queries`` (query frame indices), or by default the first query whose
best match is a true match and the first whose best match is not, as the deciding row (the first
trained network's match file at the figure row, conv5 flat) has them. Each case is two rows: the
query and the reference it was matched to. Columns: the image as the networks see it (resized and
centre-cropped), then each network's per-location activation energy (sum of squares over the
layer's channels), bilinearly upsampled over the image, scaled per image.
"""

from __future__ import annotations

import numpy as np

from vprscale.eval.style import subplots
from vprscale.io import atomic_path


def choose_cases(similarity: np.ndarray, truth: np.ndarray) -> list[tuple[int, str]]:
    """The first query whose best reference is a true match, then the first whose best is not
    (queries without a true match skipped): ``[(query, "true match" | "failure")]``."""
    best = similarity.argmax(axis=1)
    has = truth.any(axis=1)
    correct = truth[np.arange(len(best)), best]
    out = []
    for wanted, label in ((True, "true match"), (False, "failure")):
        hits = np.flatnonzero(has & (correct == wanted))
        if hits.size:
            out.append((int(hits[0]), label))
    return out


def energy_map(feature: np.ndarray, side: int) -> np.ndarray:
    """(C, H, W) activations -> (side, side) energy, bilinearly upsampled, scaled to [0, 1]."""
    import cv2

    e = (feature.astype(np.float32) ** 2).sum(axis=0)
    e = cv2.resize(e, (side, side), interpolation=cv2.INTER_LINEAR)
    lo, hi = float(e.min()), float(e.max())
    return (e - lo) / (hi - lo) if hi > lo else np.zeros_like(e)


def heatmap_figure(conf: dict, inputs: dict, output: str, threads: int = 1) -> dict:
    """Rule ``heatmap_figure``: ``conf``: ``layer``, ``queries`` (or null), ``models`` (names,
    in the order of ``inputs["models"]``), ``dataset``, ``reference``, ``query``; ``inputs``:
    ``models`` (model files), ``reference`` and ``query`` (traverse indices), ``matches`` (the
    deciding match file), ``ground_truth``; ``output``: the figure. Returns the cases drawn."""
    import torch

    from vprscale.datasets.groundtruth import load_ground_truth
    from vprscale.datasets.index import load_index
    from vprscale.deep import nets
    from vprscale.deep.extract import mean_for
    from vprscale.deep.models import load_model
    from vprscale.deep.nets.preprocess import preprocess_batch, resize_for, resize_for_caffe
    from vprscale.io import read_image
    from vprscale.match.matchfile import load_matches

    # process-wide, but set to the rule's threads as every in-process torch stage does
    torch.set_num_threads(max(1, threads))
    refs = load_index(inputs["reference"]).verify()
    queries = load_index(inputs["query"]).verify()
    sim = load_matches(inputs["matches"])
    if sim.similarity is None:
        raise ValueError(f"{inputs['matches']}: a topk match file; the heat maps need full mode")
    similarity = np.asarray(sim.similarity)
    truth, _ = load_ground_truth(inputs["ground_truth"])
    mask = truth.hard.toarray().astype(bool)
    if conf.get("queries"):
        cases = []
        for q in conf["queries"]:
            if not 0 <= int(q) < len(queries):
                raise ValueError(
                    f"figures.heatmaps.queries: {q} is not a frame of {conf['query']} "
                    f"(0..{len(queries) - 1})"
                )
            cases.append((int(q), "chosen"))
    else:
        cases = choose_cases(similarity, mask)
    images = []  # (label, image)
    for q, label in cases:
        r = int(similarity[q].argmax())
        ok = "true" if mask[q, r] else "false"
        images.append((f"query {q} ({label})", read_image(queries[q])))
        images.append((f"reference {r} (its best match: {ok})", read_image(refs[r])))
    layer = conf["layer"]
    maps: list[list[np.ndarray]] = []
    views = []
    for path in inputs["models"]:
        model, meta = load_model(path)
        model.eval()
        size = int(meta["input_size"])
        resize = resize_for(size)
        if layer not in model.taps:
            raise ValueError(f"figures.heatmaps.layer {layer!r} is not a layer of {path}")
        batch = preprocess_batch(
            [im for _, im in images],
            meta["network"],
            input_size=size,
            mean=mean_for(meta, resize),
            resize=resize,
            norm=meta.get("input_norm", "none"),
        )
        with torch.inference_mode():
            feats = nets.extract_features(model, batch, [layer])[layer].float().numpy()
        maps.append([energy_map(f, size) for f in feats])
        if not views:
            off = (resize - size) // 2
            views = [
                resize_for_caffe(im, resize)[off : off + size, off : off + size] for _, im in images
            ]
    ncols = 1 + len(inputs["models"])
    nrows = max(len(images), 1)
    fig, axes = subplots(
        nrows, ncols, figsize=(1.7 * ncols, 1.55 * nrows + 0.5), dpi=110, squeeze=False
    )
    for i, (label, _) in enumerate(images):
        axes[i][0].imshow(views[i])
        axes[i][0].set_ylabel(label, fontsize=6)
        for j, name in enumerate(conf["models"]):
            ax = axes[i][j + 1]
            ax.imshow(views[i])
            ax.imshow(maps[j][i], cmap="jet", alpha=0.5, vmin=0, vmax=1)
            if i == 0:
                ax.set_title(name, fontsize=7)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    axes[0][0].set_title("image", fontsize=7)
    fig.suptitle(
        f"{conf['dataset']}: {conf['reference']} vs {conf['query']} - {layer} activation energy "
        "(red = strong, scaled per image)",
        fontsize=8,
        x=0.01,
        ha="left",
    )
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.35 / (1.55 * nrows + 0.5)))
    with atomic_path(output) as tmp:
        fig.savefig(tmp, format="png")
    return {"cases": cases, "images": [label for label, _ in images]}
