"""Sequence matching over any method's similarity matrix (beyond the paper and VPR-Bench).

SeqSLAM's gain comes from its sequence search, not from its pixels. This post-stage runs the
core's search (:func:`vprscale.baselines.seqslam.seqslam`: local contrast enhancement along the
reference
axis, then the best straight trajectory over ``sequence_length + 1`` query frames at velocities
``v_min .. v_max``, with the improved variant's conventions: centred trajectories, traverse ends
handled, confidence ``1 - min / min2``) on the full similarity matrix ``S`` of another method's
match file, read as the difference matrix ``D = -S``. The contrast enhancement z-scores ``D``
locally, so any increasing affine map of the similarity gives the same matches.

Rows: the method's name with a ``+seq`` suffix (``cnn+seq``), the same network, layer, encoder
and weights labels as the source row, so the table key stays unique. Files:
``results/matches/{dataset}/{reference}/{query}/cnn+seq/{model}/{layer}/{encoder}.npz``.

Parameters: the ``seqslam:`` section's search keys (``enhance_window``, ``sequence_length``,
``v_min``, ``v_max``, ``v_step``, ``match_window``), overlaid with ``sequence.conf``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from vprscale.baselines import seqslam as sq
from vprscale.baselines.sad import warn_short
from vprscale.log import logger
from vprscale.match.matchfile import Matches, load_matches, save_matches

SEARCH_KEYS = ("enhance_window", "sequence_length", "v_min", "v_max", "v_step", "match_window")
SUFFIX = "+seq"


def sequence_conf(config: dict) -> dict:
    """The search parameters: ``seqslam:``'s search keys, then ``sequence.conf`` over them."""
    base = {k: v for k, v in config.get("seqslam", {}).items() if k in SEARCH_KEYS}
    own = dict((config.get("sequence") or {}).get("conf") or {})
    unknown = sorted(set(own) - set(SEARCH_KEYS))
    if unknown:
        raise ValueError(
            f"config key sequence.conf: unknown key(s) {', '.join(unknown)}; expected "
            f"{', '.join(SEARCH_KEYS)}"
        )
    conf = sq.merge_conf({**base, **own, "chunk_size": config["matching"]["chunk_size"]})
    return {k: conf[k] for k in (*SEARCH_KEYS, "chunk_size")}


def match_sequence(conf: dict, inputs: dict, output: str | Path, threads: int = 1) -> Matches:
    """Rule ``match_sequence``: sequence-match one match file (a full similarity matrix); write
    the ``+seq`` match file. conf: :func:`sequence_conf`; inputs: ``matches``."""
    match_file = inputs["matches"]
    matches = load_matches(match_file)
    if matches.similarity is None:
        raise ValueError(
            f"{match_file}: sequence matching needs the full similarity matrix, but this match "
            "file holds top-K results only (matching.mode: topk); use matching.mode: full"
        )
    S = matches.similarity.astype(np.float32, copy=False)
    warn_short(S.shape[0], conf, match_file)
    if not np.isfinite(S).all():
        raise ValueError(f"{match_file}: the similarity matrix has non-finite values")
    t0 = time.perf_counter()
    result = sq.seqslam(np.negative(S), conf, num_threads=threads)
    method = str(matches.meta.get("method", "")) + SUFFIX
    logger.info(
        "sequence search on %s (%s) in %.2f s with %s",
        match_file,
        S.shape,
        time.perf_counter() - t0,
        conf,
    )
    out = Matches(
        similarity=result["similarity"],
        confidence=result["confidence"],
        meta={**matches.meta, "method": method, "sequence": conf, "source": str(match_file)},
    )
    save_matches(output, out)
    return out


def sequence_runs(config: dict, specs: dict) -> list[dict]:
    """``sequence.runs`` checked against the cnn rows of the config (model, layer, encoder).

    Raises ``ValueError`` naming the run and what exists when a run names no cnn row, or when
    ``matching.mode`` is ``topk`` (no full similarity matrix to search).
    """
    from vprscale.deep.models import cnn_models
    from vprscale.encoders.encode import cnn_rows

    runs = list((config.get("sequence") or {}).get("runs") or [])
    if not runs:
        return []
    sequence_conf(config)  # unknown sequence.conf keys fail here, before the first job
    if config["matching"]["mode"] != "full":
        raise ValueError(
            "config key sequence.runs: sequence matching needs the full similarity matrix, but "
            "matching.mode is topk; use matching.mode: full or remove sequence.runs"
        )
    models = cnn_models(config) if "cnn" in config.get("methods", []) else []
    seen = set()
    for i, run in enumerate(runs):
        key = f"sequence.runs[{i}]"
        if run["model"] not in models:
            raise ValueError(
                f"config key {key}: model {run['model']!r} is not a cnn model "
                f"({', '.join(models) or 'none: add cnn to methods'})"
            )
        rows = cnn_rows(config, run["model"], specs)
        if (run["layer"], run["encoder"]) not in rows:
            have = ", ".join(f"{layer}/{enc}" for layer, enc in rows)
            raise ValueError(
                f"config key {key}: {run['model']} has no cnn row with layer {run['layer']!r} "
                f"and encoder {run['encoder']!r}; it has {have}"
            )
        ident = (run["model"], run["layer"], run["encoder"])
        if ident in seen:
            raise ValueError(f"config key {key}: {ident} is listed twice")
        seen.add(ident)
    return runs
