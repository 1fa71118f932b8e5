"""Place recognition on held-out places, measured during training: the instrument of invariance.

Top-1 on the validation split says how well a network tells its *training* cameras apart. What
the paper wants of it is another thing: features that recognise a place never seen in training
through day, dusk, night, snow and fog. :class:`PlaceValidation` measures exactly that on
held-out cameras (places that are no class of the store, e.g. the synthetic archive's
``holdout`` cameras, :mod:`vprscale.synthetic.webcams`): each held-out camera has one reference
image (``day``) and one query image per other condition; for each condition every query is
matched (cosine similarity of the layer's descriptor) against all the held-out references, and

- ``r1``: the fraction of queries whose best match is their own camera (Recall@1), and
- ``auc``: the area under the precision-recall curve of those best matches, swept over the
  best-match score (:func:`vprscale.eval.metrics.auc`, the benchmark tables' ``auc``),

per layer. Descriptors: conv maps by the paper's multi-scale pyramid max pooling (S = 1..4, 30
cells per map, :func:`vprscale.encoders.pooling.multiscale_pool`), fc layers as they are; both
L2-normalised. The images are preprocessed once (the validation transform, so the model's front
end), and one forward pass gives every layer.

A **held-out route** (the archive's ``holdout_route``, generated with ``holdout_route_frames``)
is scored beside them as conditions ``route_<condition>``: its frames of each condition against
its ``day`` frames, frame-aligned with +-2 frames, as the route benchmark scores a traverse.
With ``holdout_routes`` n > 1 there are n such streets, matched as one database of all their
day frames (a match on another street is wrong): one street is too few to judge by.
Held-out places are told apart from other cameras in other poses; route frames from frames 3 m
away in the same pose, which is what the benchmark's routes ask. ``train.select_conditions``
can name them (``[route_night, route_winter]``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch
from torch import nn

from vprscale.io import read_image

REFERENCE_CONDITION = "day"
PLACE_METRICS = ("r1", "auc")
ROUTE_PREFIX = "route_"  # the held-out route's conditions: route_dusk, route_night, ...
ROUTE_TOLERANCE = 2  # frames, as the route benchmark's ground truth (VPR-Bench's convention)


def read_places(manifest: str | Path) -> dict[str, dict[str, Path]]:
    """``{camera: {condition: image path}}`` of a manifest's ``holdout`` section (files relative
    to the manifest's folder); ``ValueError`` naming the file when it has none or a camera lacks
    the reference condition."""
    manifest = Path(manifest)
    with open(manifest) as fh:
        data = json.load(fh)
    holdout = data.get("holdout")
    if not isinstance(holdout, dict) or not holdout:
        raise ValueError(
            f"{manifest}: no 'holdout' section (held-out places): generate the archive with "
            "holdout_cameras > 0"
        )
    places: dict[str, dict[str, Path]] = {}
    for camera, entries in sorted(holdout.items()):
        images = {e["condition"]: manifest.parent / e["file"] for e in entries}
        if REFERENCE_CONDITION not in images:
            raise ValueError(f"{manifest}: held-out camera {camera} has no {REFERENCE_CONDITION!r}")
        places[camera] = images
    return places


def read_route(manifest: str | Path) -> tuple[dict[str, list[Path]], int] | None:
    """``({condition: frame paths}, frames per route)`` of a manifest's ``holdout_route`` (the
    webcam generator's ``holdout_route_frames`` and ``holdout_routes``: each condition's frames
    are every route's in turn), or None when it has none; ``ValueError`` naming the file when
    the traverses differ in length, lack the reference condition or do not split into routes of
    ``route_frames`` (a manifest without it holds one route)."""
    manifest = Path(manifest)
    with open(manifest) as fh:
        route = json.load(fh).get("holdout_route")
    if not route:
        return None
    traverses = {c: [manifest.parent / f for f in files] for c, files in route["traverses"].items()}
    lengths = {len(files) for files in traverses.values()}
    if REFERENCE_CONDITION not in traverses or len(lengths) != 1:
        raise ValueError(
            f"{manifest}: holdout_route needs a {REFERENCE_CONDITION!r} traverse and traverses of "
            f"one length, got {', '.join(f'{c} ({len(f)})' for c, f in traverses.items())}"
        )
    (length,) = lengths
    per_route = route.get("route_frames", length)
    bad = isinstance(per_route, bool) or not isinstance(per_route, int) or per_route < 1
    if bad or length % per_route:
        raise ValueError(
            f"{manifest}: holdout_route.route_frames must divide the traverses' {length} frames, "
            f"got {per_route!r}"
        )
    return traverses, per_route


def route_scores(ref: np.ndarray, query: np.ndarray, route_frames: int | None = None) -> dict:
    """``r1`` and ``auc`` of route frames ``query[i]`` against ``ref`` (frame i is frame i; a
    best match within :data:`ROUTE_TOLERANCE` frames is correct), as the route benchmark.
    ``route_frames``: the frames are several routes of that many frames each, in turn, matched
    as one database; a match on another route is wrong however close its number."""
    from vprscale.eval.metrics import auc

    sim = query @ ref.T
    best = sim.argmax(axis=1)
    score = sim[np.arange(len(sim)), best]
    index = np.arange(len(sim))
    correct = np.abs(best - index) <= ROUTE_TOLERANCE
    if route_frames is not None:
        correct &= best // route_frames == index // route_frames
    return {
        "r1": float(correct.mean()),
        "auc": float(auc(score, correct, np.ones(len(sim), bool))),
    }


def place_columns(conditions: Sequence[str]) -> list[str]:
    """The history columns of the place validation at the chosen layer."""
    return [f"place_{c}_{m}" for c in conditions for m in PLACE_METRICS]


def _descriptor(x: torch.Tensor) -> np.ndarray:
    from vprscale.encoders.pooling import multiscale_pool

    a = x.float().numpy()
    d = multiscale_pool(a) if a.ndim == 4 else a.reshape(len(a), -1)
    d = d.astype(np.float64)
    norms = np.linalg.norm(d, axis=1, keepdims=True)
    return d / np.maximum(norms, 1e-12)


def place_scores(ref: np.ndarray, query: np.ndarray) -> dict[str, float]:
    """``r1`` and ``auc`` of queries ``query[i]`` (place i) against references ``ref`` (L2
    normalised rows, place i at row i)."""
    from vprscale.eval.metrics import auc

    sim = query @ ref.T
    best = sim.argmax(axis=1)
    score = sim[np.arange(len(sim)), best]
    correct = best == np.arange(len(sim))
    return {
        "r1": float(correct.mean()),
        "auc": float(auc(score, correct, np.ones(len(sim), bool))),
    }


class PlaceValidation:
    """Held-out places of a manifest, preprocessed once by ``transform``; ``self(model, device)``
    returns ``{layer: {condition: {"r1", "auc"}}}`` for ``layers`` (see the module)."""

    def __init__(
        self,
        manifest: str | Path,
        transform: Callable[[np.ndarray], torch.Tensor],
        layers: Sequence[str],
        size: int | None = None,
    ) -> None:
        import cv2

        def load(path: Path) -> torch.Tensor:
            image = read_image(path)
            if size is not None and image.shape[:2] != (size, size):  # as curation resizes
                image = cv2.resize(image, (size, size), interpolation=cv2.INTER_AREA)
            return transform(image)

        self.manifest = Path(manifest)
        places = read_places(self.manifest)
        self.cameras = list(places)
        conditions = [c for c in next(iter(places.values())) if c != REFERENCE_CONDITION]
        self.conditions = [c for c in conditions if all(c in p for p in places.values())]
        self.layers = list(layers)
        self.tensors = {
            condition: torch.stack([load(places[camera][condition]) for camera in self.cameras])
            for condition in [REFERENCE_CONDITION, *self.conditions]
        }
        # the held-out route, when the archive has one: its conditions join as route_<c>
        route = read_route(self.manifest)
        self.route_frames = route[1] if route else None
        self.route_tensors = (
            {c: torch.stack([load(p) for p in files]) for c, files in route[0].items()}
            if route
            else {}
        )
        self.conditions += [
            ROUTE_PREFIX + c for c in self.route_tensors if c != REFERENCE_CONDITION
        ]

    def __len__(self) -> int:
        return len(self.cameras)

    @torch.no_grad()
    def _descriptors(self, model, device, tensors) -> dict[str, dict[str, np.ndarray]]:
        from vprscale.deep.nets import extract_features

        descriptors: dict[str, dict[str, np.ndarray]] = {layer: {} for layer in self.layers}
        for condition, batch in tensors.items():
            parts: dict[str, list[np.ndarray]] = {layer: [] for layer in self.layers}
            for start in range(0, len(batch), 64):
                x = batch[start : start + 64].to(device)
                feats = extract_features(model, x, self.layers)
                for layer in self.layers:
                    parts[layer].append(_descriptor(feats[layer].cpu()))
            for layer in self.layers:
                descriptors[layer][condition] = np.concatenate(parts[layer])
        return descriptors

    def __call__(self, model: nn.Module, device: torch.device | str = "cpu") -> dict:
        places = self._descriptors(model, device, self.tensors)
        route = self._descriptors(model, device, self.route_tensors)
        result = {}
        for layer in self.layers:
            d, r = places[layer], route[layer]
            result[layer] = {
                c: (
                    route_scores(
                        r[REFERENCE_CONDITION], r[c.removeprefix(ROUTE_PREFIX)], self.route_frames
                    )
                    if c.startswith(ROUTE_PREFIX)
                    else place_scores(d[REFERENCE_CONDITION], d[c])
                )
                for c in self.conditions
            }
        return result


def place_row(result: dict, layer: str, conditions: Sequence[str]) -> dict[str, float]:
    """The history columns (:func:`place_columns`) of ``result`` at ``layer``."""
    row = {}
    for c in conditions:
        for m in PLACE_METRICS:
            row[f"place_{c}_{m}"] = result.get(layer, {}).get(c, {}).get(m, math.nan)
    return row


def place_long_rows(result: dict, iteration: int) -> list[dict]:
    """``places.csv`` rows: iteration, layer, condition, r1, auc."""
    return [
        {"iteration": iteration, "layer": layer, "condition": c, **scores}
        for layer, per in result.items()
        for c, scores in per.items()
    ]
