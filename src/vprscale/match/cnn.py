"""The ``cnn`` method: a layer's flattened activations (encoder ``none``, read from the feature
cache :mod:`vprscale.deep.extract` writes) or an encoder's descriptors, compared across a pair with
the row's metric through :func:`vprscale.match.matchfile.match_descriptors`."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from vprscale.io import damaged, open_h5
from vprscale.log import logger
from vprscale.match.matchfile import Matches, match_descriptors, save_matches


def read_layer(path: str | Path, layer: str) -> np.ndarray:
    """One layer of a feature file as float32 ``(N, ...)``; an error names the file and layer."""
    path = Path(path)
    with open_h5(path, "feature file") as h5:
        if layer not in h5:
            raise KeyError(f"{path}: no layer {layer!r}; it has {', '.join(h5.keys())}")
        try:
            return np.asarray(h5[layer], dtype=np.float32)
        except OSError as err:  # a data block past a truncated end
            raise damaged(path, "feature file", err) from None


def match_row(
    conf: dict,
    row: dict,
    query_file: str | Path,
    reference_file: str | Path,
    output: str | Path,
) -> Matches:
    """``cnn`` matches of one row (``layer``, ``encoder``, ``metric``): a layer's flattened
    activations (encoder ``none``, read from the feature files) or an encoder's descriptors of a
    layer label (read from its descriptor files, the same one-dataset-per-label layout)."""
    layer, encoder, metric = row["layer"], row["encoder"], row["metric"]
    query = read_layer(query_file, layer)
    reference = read_layer(reference_file, layer)
    query, reference = query.reshape(len(query), -1), reference.reshape(len(reference), -1)
    if query.shape[1] != reference.shape[1]:
        raise ValueError(
            f"{layer}/{encoder}: query descriptors {query_file} have {query.shape[1]} "
            f"dimensions but reference descriptors {reference_file} have {reference.shape[1]}"
        )
    meta = {
        "method": "cnn",
        "model": conf["model"],
        "layer": layer,
        "encoder": encoder,
        "weights": conf["weights"],
    }
    t0 = time.perf_counter()
    matches = match_descriptors(query, reference, metric, conf["matching"], meta)
    logger.info(
        "cnn %s/%s/%s: %s x %s, %s in %.2f s",
        conf["model"],
        layer,
        encoder,
        query.shape,
        reference.shape,
        metric,
        time.perf_counter() - t0,
    )
    save_matches(output, matches)
    return matches


def match_cnn(conf: dict, inputs: dict[str, str], output: str | list[str]) -> None:
    """Rule ``match_cnn_<group>``: :func:`match_row` for every row of one model and pair, in one
    process.

    ``conf``: ``model``, ``weights`` (its label), ``matching`` (the ``matching:`` block) and
    ``rows`` (``layer``, ``encoder``, ``metric``, in the order of ``output``); ``inputs`` has
    ``query_<encoder>`` and ``reference_<encoder>`` of every encoder of the rows.
    """
    rows = conf["rows"]
    output = [output] if isinstance(output, str) else list(output)  # one row: a single file
    if len(rows) != len(output):
        raise ValueError(f"{len(rows)} rows but {len(output)} match files")
    for row, out in zip(rows, output, strict=True):
        encoder = row["encoder"]
        missing = [k for k in (f"query_{encoder}", f"reference_{encoder}") if k not in inputs]
        if missing:
            raise KeyError(f"no input file(s) {', '.join(missing)} for encoder {encoder!r}")
        match_row(conf, row, inputs[f"query_{encoder}"], inputs[f"reference_{encoder}"], out)
