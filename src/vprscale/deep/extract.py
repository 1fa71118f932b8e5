"""Per-layer CNN features of every frame of a traverse (rule ``extract_features``).

Feature cache (what the encoders and the ``cnn`` method read; never recomputed by later
stages)::

    results/features/{dataset}/{traverse}/{model}.h5
        /{layer}     (N, C, H, W) for conv layers, (N, D) for fc layers, in frame order,
                     post-ReLU as Caffe's in-place ReLU leaves them (fc8: the logits);
                     dtype cnn.feature_dtype (float32 default, float16 allowed); stored
                     losslessly compressed (vprscale.io.h5_array_options: Zstandard level
                     1, chunks of whole frames), read back bit for bit
        attrs        model, network, weights (the tables' label), layers, input_size,
                     n_images, images (JSON list of the frames, relative to the dataset root),
                     index_fingerprint (of the traverse's index), dtype

One forward pass per batch gives every layer (:func:`vprscale.deep.nets.extract_features`). Images
are preprocessed as Caffe does (BGR, 0-255, mean subtracted, resized to 256x256, centre crop of
the network's input size). The ``cnn`` matches of these features are
:mod:`vprscale.match.cnn`'s.
"""

from __future__ import annotations

import json
import time

import numpy as np

from vprscale.datasets.index import load_index
from vprscale.io import atomic_path, h5_array_options, h5py_filters, read_image
from vprscale.log import job_threads, logger


def mean_for(meta: dict, resize: int):
    """The mean a model file's images are preprocessed with: its ``mean`` image (resized to
    ``resize`` if the crop is not Caffe's 227 of 256), else None (the network's per-channel
    mean)."""
    mean = meta.get("mean")
    if mean is None:
        return None
    mean = np.asarray(mean, dtype=np.float32)
    if mean.shape[1:] != (resize, resize):
        import cv2

        mean = np.stack(
            [cv2.resize(c, (resize, resize), interpolation=cv2.INTER_AREA) for c in mean]
        )
    return mean


def check_model_meta(meta: dict, expect: dict | None, path) -> None:
    """Refuse a model file whose meta is not the configured model's (``expect``: ``network``,
    ``input_size``, ``input_norm``, ``weights``), naming the file, each key and both values.

    Snakemake reruns a model whose config changed only from its metadata (``.snakemake/``); a
    results tree copied or restored without it keeps the old ``model.pt``, and features of an
    old front end would otherwise be reported under the new config."""
    if not expect:
        return
    found = {  # load_model has refused a meta without network or input_size
        "network": meta["network"],
        "input_size": int(meta["input_size"]),
        "input_norm": meta.get("input_norm", "none"),
        "weights": meta.get("weights"),
    }
    wrong = [
        f"{key} {found[key]!r} (the config says {value!r})"
        for key, value in expect.items()
        if found[key] != value
    ]
    if wrong:
        raise ValueError(
            f"{path}: the model file is not the configured model: {'; '.join(wrong)}. It was "
            "made under another config; rerun its job (snakemake --forcerun init_model or "
            "train_model, or delete the file) so that it is rebuilt"
        )


def extract_features(
    conf: dict, inputs: dict, output: str, threads: int = 1
) -> dict[str, tuple[int, ...]]:
    """Rule ``extract_features``: every configured layer of a model for the frames of one
    traverse; returns the shape of each layer's features.

    ``conf``: ``model`` (its name), ``weights`` (its weights label, :func:`weights_label
    <vprscale.deep.models.weights_label>`), ``layers`` (:func:`cnn_layers
    <vprscale.deep.models.cnn_layers>`), ``dtype`` (``cnn.feature_dtype``), ``batch_size``
    (``cnn.batch_size``), ``channels_last`` (``cnn.channels_last``). ``inputs``: ``model`` (its
    model file) and ``index`` (the traverse's index). ``output``: the feature file
    ``results/features/<d>/<t>/<m>.h5``. ``threads``: torch threads and image readers.
    """
    h5py = h5py_filters()
    import torch

    from vprscale.deep import nets
    from vprscale.deep.models import load_model
    from vprscale.deep.nets.preprocess import preprocess_batch, resize_for

    # process-wide, but every extraction runs in-process with its rule's threads (the same
    # count for all of them), so no job beside it sees another value
    torch.set_num_threads(max(1, threads))
    model_name, label, layers = conf["model"], conf["weights"], list(conf["layers"])
    model, meta = load_model(inputs["model"])
    check_model_meta(meta, conf.get("expect"), inputs["model"])
    network = meta["network"]
    index = load_index(inputs["index"])
    paths = index.verify()
    dtype = np.dtype(conf["dtype"])
    batch_size = int(conf["batch_size"])
    channels_last = bool(conf["channels_last"])
    model.eval()
    if channels_last:
        model = model.to(memory_format=torch.channels_last)
    resize = resize_for(int(meta["input_size"]))
    norm = meta.get("input_norm", "none")
    mean = mean_for(meta, resize)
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
        job_threads(threads) as pool,
    ):
        datasets = {}
        for start in range(0, len(paths), batch_size):
            chunk = paths[start : start + batch_size]
            images = list(pool.map(read_image, chunk))
            batch = preprocess_batch(
                images, network, input_size=meta["input_size"], mean=mean, resize=resize, norm=norm
            )
            if channels_last:
                batch = batch.contiguous(memory_format=torch.channels_last)
            with torch.inference_mode():
                feats = nets.extract_features(model, batch, layers)
            for layer in layers:
                arr = feats[layer].float().contiguous().numpy().astype(dtype, copy=False)
                if layer not in datasets:
                    shapes[layer] = arr.shape[1:]
                    shape = (len(paths), *arr.shape[1:])
                    datasets[layer] = h5.create_dataset(
                        layer, shape=shape, dtype=dtype, **h5_array_options(shape, dtype)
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
