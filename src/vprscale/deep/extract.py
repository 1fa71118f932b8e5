"""Per-layer CNN features of every frame of a traverse, and ``cnn`` matches between two traverses.

Feature cache (what the encoders read; never recomputed by later stages)::

    results/features/{dataset}/{traverse}/{model}.h5
        /{layer}     (N, C, H, W) for conv layers, (N, D) for fc layers, in frame order,
                     post-ReLU as Caffe's in-place ReLU leaves them (fc8: the logits);
                     dtype cnn.feature_dtype (float32 default, float16 allowed)
        attrs        model, network, weights (the tables' label), layers, input_size,
                     n_images, images (JSON list of the frames, relative to the dataset root),
                     index_fingerprint (of the traverse's index), dtype

One forward pass per batch gives every layer (:func:`vprscale.deep.nets.extract_features`). Images
are preprocessed as Caffe does (BGR, 0-255, mean subtracted, resized to 256x256, centre crop of
the network's input size).

``cnn`` matches compare a layer's flattened activations (encoder ``none``) with
``cnn.metric`` (cosine by default) through :func:`vprscale.match.matchfile.match_descriptors`.
"""

from __future__ import annotations

import json
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from vprscale.datasets.index import load_index
from vprscale.io import atomic_path, read_image
from vprscale.log import logger
from vprscale.match.matchfile import Matches, match_descriptors, save_matches


def extract_stage(
    config: dict,
    model_name: str,
    model_file: str | Path,
    index_file: str | Path,
    output: str | Path,
    threads: int = 1,
) -> dict[str, tuple[int, ...]]:
    """Extract every configured layer of ``model_name`` for the frames of one traverse index."""
    import h5py
    import torch

    from vprscale.deep.models import cnn_layers, load_model, weights_label
    from vprscale.deep.nets import extract_features
    from vprscale.deep.nets.preprocess import preprocess_batch, resize_for

    cnn = config["cnn"]
    torch.set_num_threads(max(1, threads))
    model, meta = load_model(model_file)
    network = meta["network"]
    layers = cnn_layers(config, model_name)
    index = load_index(index_file)
    paths = index.verify()
    dtype = np.dtype(cnn["feature_dtype"])
    batch_size = int(cnn["batch_size"])
    channels_last = bool(cnn.get("channels_last", True))
    model.eval()
    if channels_last:
        model = model.to(memory_format=torch.channels_last)
    label = weights_label(config, model_name)
    resize = resize_for(int(meta["input_size"]))
    logger.info(
        "extracting %s of %s (%s, weights %s) for %d frames of %s/%s, batch %d, %s",
        ", ".join(layers),
        model_name,
        network,
        label,
        len(paths),
        index.dataset,
        index.traverse,
        batch_size,
        dtype,
    )
    shapes: dict[str, tuple[int, ...]] = {}
    t0 = time.perf_counter()
    with (
        atomic_path(output) as tmp,
        h5py.File(tmp, "w") as h5,
        ThreadPoolExecutor(max(1, threads)) as pool,
    ):
        datasets = {}
        for start in range(0, len(paths), batch_size):
            chunk = paths[start : start + batch_size]
            images = list(pool.map(read_image, chunk))
            batch = preprocess_batch(images, network, input_size=meta["input_size"], resize=resize)
            if channels_last:
                batch = batch.contiguous(memory_format=torch.channels_last)
            with torch.inference_mode():
                feats = extract_features(model, batch, layers)
            for layer in layers:
                arr = feats[layer].float().contiguous().numpy().astype(dtype, copy=False)
                if layer not in datasets:
                    shapes[layer] = arr.shape[1:]
                    datasets[layer] = h5.create_dataset(
                        layer, shape=(len(paths), *arr.shape[1:]), dtype=dtype
                    )
                datasets[layer][start : start + len(chunk)] = arr
        h5.attrs.update(
            {
                "model": model_name,
                "network": network,
                "weights": label,
                "layers": json.dumps(layers),
                "input_size": int(meta["input_size"]),
                "n_images": len(paths),
                "images": json.dumps(index.images),
                "index_fingerprint": index.fingerprint,
                "dtype": dtype.name,
            }
        )
    elapsed = time.perf_counter() - t0
    logger.info(
        "%d frames in %.1f s (%.1f images/s); shapes %s",
        len(paths),
        elapsed,
        len(paths) / max(elapsed, 1e-9),
        shapes,
    )
    return shapes


def read_layer(path: str | Path, layer: str) -> np.ndarray:
    """One layer of a feature file as float32 ``(N, ...)``; an error names the file and layer."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"feature file not found: {path}")
    with h5py.File(path, "r") as h5:
        if layer not in h5:
            raise KeyError(f"{path}: no layer {layer!r}; it has {', '.join(h5.keys())}")
        return np.asarray(h5[layer], dtype=np.float32)


def cnn_match_stage(
    config: dict,
    model_name: str,
    layer: str,
    query_features: str | Path,
    reference_features: str | Path,
    output: str | Path,
    encoder: str = "none",
    metric: str | None = None,
) -> Matches:
    """``cnn`` matches of one row: a layer's flattened activations (encoder ``none``, read from
    the feature files) or an encoder's descriptors of a layer label (read from its descriptor
    files, the same one-dataset-per-label layout). ``metric`` defaults to ``cnn.metric``."""
    from vprscale.deep.models import weights_label

    metric = metric or config["cnn"]["metric"]
    query = read_layer(query_features, layer)
    reference = read_layer(reference_features, layer)
    query, reference = query.reshape(len(query), -1), reference.reshape(len(reference), -1)
    if query.shape[1] != reference.shape[1]:
        raise ValueError(
            f"{layer}/{encoder}: query descriptors {query_features} have {query.shape[1]} "
            f"dimensions but reference descriptors {reference_features} have {reference.shape[1]}"
        )
    meta = {
        "method": "cnn",
        "model": model_name,
        "layer": layer,
        "encoder": encoder,
        "weights": weights_label(config, model_name),
    }
    t0 = time.perf_counter()
    matches = match_descriptors(query, reference, metric, config["matching"], meta)
    logger.info(
        "cnn %s/%s/%s: %s x %s, %s in %.2f s",
        model_name,
        layer,
        encoder,
        query.shape,
        reference.shape,
        metric,
        time.perf_counter() - t0,
    )
    save_matches(output, matches)
    return matches


def cnn_match_rows_stage(
    config: dict,
    model_name: str,
    rows: list[dict],
    inputs: dict[str, str | Path],
    outputs: list[str | Path],
) -> None:
    """:func:`cnn_match_stage` for every row (``layer``, ``encoder``, ``metric``) of one model and
    pair, in one process. ``inputs`` has ``query_<encoder>`` and ``reference_<encoder>``."""
    if len(rows) != len(outputs):
        raise ValueError(f"{len(rows)} rows but {len(outputs)} match files")
    for row, output in zip(rows, outputs, strict=True):
        encoder = row["encoder"]
        missing = [k for k in (f"query_{encoder}", f"reference_{encoder}") if k not in inputs]
        if missing:
            raise KeyError(f"no input file(s) {', '.join(missing)} for encoder {encoder!r}")
        cnn_match_stage(
            config,
            model_name,
            row["layer"],
            inputs[f"query_{encoder}"],
            inputs[f"reference_{encoder}"],
            output,
            encoder=encoder,
            metric=row.get("metric"),
        )
