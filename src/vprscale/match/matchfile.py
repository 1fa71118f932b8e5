"""The match file: what every method writes and the evaluation reads.

One ``.npz`` per (dataset, reference, query, method) holding, with the convention of
:mod:`vprscale.match.similarity` (rows = queries, columns = references, higher = more similar):

- ``similarity`` ``(Q, R)`` float32: the full matrix (``full`` mode), or
- ``indices`` / ``scores`` ``(Q, K)``: each query's K best references, best first (``topk`` mode);
- ``confidence`` ``(Q,)`` float32, optional: a per-query confidence of the best match that the
  precision-recall curve thresholds instead of the best similarity (SeqSLAM's best-vs-second
  ratio);
- ``meta``: a JSON string (method, metric, parameters).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vprscale.io import save_npz
from vprscale.match.similarity import TopK, similarity_matrix, to_float32, topk_faiss


@dataclass
class Matches:
    similarity: np.ndarray | None = None
    topk: TopK | None = None
    confidence: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        if (self.similarity is None) == (self.topk is None):
            raise ValueError(
                "Matches needs exactly one of a full similarity matrix or a top-K result"
            )

    @property
    def n_queries(self) -> int:
        return (self.similarity if self.similarity is not None else self.topk.indices).shape[0]


def save_matches(path: str | Path, matches: Matches) -> None:
    """Write a match file atomically."""
    arrays: dict[str, np.ndarray] = {"meta": np.array(json.dumps(matches.meta))}
    if matches.similarity is not None:
        arrays["similarity"] = to_float32(matches.similarity)  # finite stays finite
    else:
        arrays["indices"] = matches.topk.indices
        arrays["scores"] = matches.topk.scores
    if matches.confidence is not None:
        if matches.confidence.shape != (matches.n_queries,):
            raise ValueError(
                f"confidence must have shape ({matches.n_queries},), got {matches.confidence.shape}"
            )
        arrays["confidence"] = to_float32(matches.confidence)
    save_npz(path, **arrays)


def load_matches(path: str | Path) -> Matches:
    """Read a match file written by :func:`save_matches`."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"match file not found: {path}")
    with np.load(path) as data:
        keys = set(data.files)
        meta = json.loads(str(data["meta"])) if "meta" in keys else {}
        confidence = data["confidence"] if "confidence" in keys else None
        if "similarity" in keys:
            return Matches(similarity=data["similarity"], confidence=confidence, meta=meta)
        if {"indices", "scores"} <= keys:
            topk = TopK(indices=data["indices"], scores=data["scores"])
            return Matches(topk=topk, confidence=confidence, meta=meta)
    raise ValueError(f"{path}: not a match file (needs 'similarity' or 'indices' and 'scores')")


def match_descriptors(
    query: np.ndarray, reference: np.ndarray, metric: str, conf: dict, meta: dict | None = None
) -> Matches:
    """Compare descriptors as the config's ``matching`` section says (``full`` or ``topk``)."""
    meta = {"metric": metric, "mode": conf["mode"], **(meta or {})}
    if conf["mode"] == "topk":
        topk = topk_faiss(query, reference, metric, conf["k"], chunk_size=conf["chunk_size"])
        return Matches(topk=topk, meta=meta)
    sim = similarity_matrix(query, reference, metric, chunk_size=conf["chunk_size"])
    return Matches(similarity=sim, meta=meta)
