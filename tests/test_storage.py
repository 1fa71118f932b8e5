"""The array caches' storage: lossless HDF5 compression of the feature and descriptor files
(:data:`vprscale.io.H5_COMPRESSION`), read back bit for bit; checkpoint removal is in
``test_train.py`` (``test_a_finished_run_removes_its_checkpoint_...``)."""

from __future__ import annotations

import json
import re

import h5py
import numpy as np
import pytest

from vprscale.datasets.index import TraverseIndex, save_index
from vprscale.io import (
    H5_CHUNK_BYTES,
    H5_DESCRIPTOR_LEVEL,
    H5_FEATURE_LEVEL,
    H5_ZSTD_FILTER,
    h5_array_options,
    h5_compression,
    write_image,
)


def zstd_level(dataset) -> int | None:
    """The Zstandard level of an HDF5 dataset, or None when it has no such filter."""
    filters = dataset._filters
    return filters[str(H5_ZSTD_FILTER)][0] if str(H5_ZSTD_FILTER) in filters else None


def test_array_options_chunk_whole_frames_of_at_least_the_target_size():
    assert h5_compression(3) == {"compression": 32015, "compression_opts": (3,), "shuffle": False}
    conv = h5_array_options((150, 384, 7, 7), np.float32)  # 75 KiB a frame
    assert conv == {"chunks": (1, 384, 7, 7), **h5_compression(H5_FEATURE_LEVEL)}
    assert h5_array_options((150, 4096), np.float32, 6)["compression_opts"] == (6,)
    fc7 = h5_array_options((150, 4096), np.float32)  # 16 KiB a frame: 4 frames a chunk
    assert fc7["chunks"] == (4, 4096) and 4 * 4096 * 4 >= H5_CHUNK_BYTES
    assert h5_array_options((150, 4096), np.float16)["chunks"] == (8, 4096)
    assert h5_array_options((150, 16), np.float32)["chunks"] == (150, 16)  # all, fewer than 64 KiB
    assert h5_array_options((1, 3), np.float32)["chunks"] == (1, 3)
    assert h5_array_options((0, 3), np.float32) == {}  # HDF5 cannot chunk an empty dataset


def _traverse(tmp_path, n=7):
    """A traverse of ``n`` random images and its index."""
    rng = np.random.default_rng(0)
    paths = []
    for i in range(n):
        path = tmp_path / "frames" / f"{i:03d}.png"
        write_image(path, rng.integers(0, 256, (40, 56, 3), dtype=np.uint8))
        paths.append(path)
    index = tmp_path / "index.json"
    save_index(index, TraverseIndex.from_paths("d", "t", tmp_path / "frames", paths, "listing"))
    return index


def _model(tmp_path, network="amosnet"):
    from vprscale.deep.models import init_model, model_conf

    config = {"models": {"m": {"network": network, "input_size": 67, "num_classes": 5}}}
    out = tmp_path / "model.pt"
    init_model(model_conf(config, "m"), {}, out)
    return out


def _arrays(path) -> dict:
    with h5py.File(path) as h5:
        return {name: h5[name][()] for name in h5}


def _plain(monkeypatch, module):
    """The writer of ``module`` as it was before compression: contiguous, unfiltered."""
    monkeypatch.setattr(module, "h5_array_options", lambda shape, dtype, level=1: {})


def _identical(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for name in a:
        assert a[name].dtype == b[name].dtype and a[name].shape == b[name].shape, name
        assert a[name].tobytes() == b[name].tobytes(), name  # bit for bit, NaN and -0 too


@pytest.mark.parametrize("dtype", ["float32", "float16"])
def test_feature_files_are_compressed_and_read_back_bit_for_bit(tmp_path, monkeypatch, dtype):
    import torch

    from vprscale.deep import extract
    from vprscale.deep.extract import extract_features
    from vprscale.deep.models import cnn_layers
    from vprscale.encoders.encode import FeatureChunks
    from vprscale.match.cnn import read_layer

    torch.set_num_threads(1)
    index, model = _traverse(tmp_path), _model(tmp_path)
    layers = cnn_layers({"models": {"m": {"network": "amosnet"}}}, "m")
    conf = {
        "model": "m",
        "weights": "random-init",
        "layers": layers,
        "dtype": dtype,
        "batch_size": 3,  # writes of 3 frames into chunks of 1 (conv) and 4 or 8 (fc7)
        "channels_last": False,
    }
    inputs = {"model": model, "index": index}
    packed, plain = tmp_path / "packed.h5", tmp_path / "plain.h5"
    extract_features(conf, inputs, packed)
    with monkeypatch.context() as patch:
        _plain(patch, extract)
        extract_features(conf, inputs, plain)
    with h5py.File(packed) as a, h5py.File(plain) as b:
        for layer in layers:
            assert zstd_level(a[layer]) == H5_FEATURE_LEVEL
            assert not a[layer].shuffle and a[layer].chunks[1:] == a[layer].shape[1:]
            assert b[layer].compression is None and zstd_level(b[layer]) is None
        assert dict(a.attrs) == dict(b.attrs)
        assert json.loads(a.attrs["layers"]) == layers
    assert packed.stat().st_size < plain.stat().st_size  # post-ReLU maps: many exact zeros
    _identical(_arrays(packed), _arrays(plain))
    # what the readers get: the cnn method's layers and the encoders' streamed chunks
    for layer in layers:
        assert read_layer(packed, layer).tobytes() == read_layer(plain, layer).tobytes()
    chunks = FeatureChunks(packed, ["conv5", "conv6"], 2)
    for got, want in zip(chunks(), FeatureChunks(plain, ["conv5", "conv6"], 2)(), strict=True):
        assert all(g.tobytes() == w.tobytes() for g, w in zip(got, want, strict=True))


def test_descriptor_files_are_compressed_and_read_back_bit_for_bit(tmp_path, monkeypatch):
    from vprscale.encoders import encode as stage
    from vprscale.encoders import get_encoder

    rng = np.random.default_rng(1)
    feats = tmp_path / "features.h5"
    with h5py.File(feats, "w") as h5:  # post-ReLU-like maps, with exact zeros
        for layer in ("conv5", "conv6"):
            h5[layer] = np.maximum(rng.standard_normal((23, 16, 5, 5), dtype=np.float32), 0)
        h5.attrs.update({"model": "m", "images": json.dumps([f"{i}.png" for i in range(23)])})
    for name, labels in (
        ("multiscale", ["conv5", "conv6"]),
        ("holistic", ["conv5"]),
        ("crosslayer", ["conv5+conv6"]),
    ):
        conf = dict(get_encoder(name).default_conf)
        if name == "crosslayer":
            conf["pca_dim"] = 6
        job = {
            "encoder": name,
            "type": name,
            "conf": conf,
            "labels": labels,
            "plugin": None,
            "chunk_size": 5,  # writes of 5 rows
        }
        inputs = {"features": feats}
        if get_encoder(name).fitted(conf):
            inputs["state"] = tmp_path / f"{name}.npz"
            stage.fit_encoder(job, inputs, inputs["state"])
        packed, plain = tmp_path / f"{name}.h5", tmp_path / f"{name}_plain.h5"
        stage.encode(job, inputs, packed)
        with monkeypatch.context() as patch:
            _plain(patch, stage)
            stage.encode(job, inputs, plain)
        with h5py.File(packed) as a:
            for label in labels:
                assert zstd_level(a[label]) == H5_DESCRIPTOR_LEVEL and a[label].dtype == np.float32
                assert a[label].chunks[1:] == a[label].shape[1:]  # whole rows
        _identical(_arrays(packed), _arrays(plain))


def test_a_truncated_compressed_feature_file_names_itself(tmp_path):
    from vprscale.encoders.encode import FeatureChunks
    from vprscale.match.cnn import read_layer

    feats = tmp_path / "f.h5"
    rng = np.random.default_rng(2)
    shape = (40, 64, 6, 6)
    with h5py.File(feats, "w") as h5:
        h5.create_dataset("conv5", data=rng.random(shape, dtype=np.float32))
        h5.create_dataset(
            "conv6",
            data=rng.random(shape, dtype=np.float32),
            **h5_array_options(shape, np.float32),
        )
    data = feats.read_bytes()
    feats.write_bytes(data[: len(data) * 3 // 4])
    for read in (
        lambda: read_layer(feats, "conv6"),
        lambda: list(FeatureChunks(feats, ["conv6"], 4)()),
    ):
        with pytest.raises(OSError, match=r"f\.h5: cannot read this feature file .* --force "):
            read()


def test_extraction_refuses_a_model_file_of_another_config(tmp_path):
    """A model.pt left from an older config (a results tree copied without .snakemake/, whose
    params trigger cannot fire) is refused, naming the file, the key and both values."""
    from vprscale.deep.extract import extract_features

    index, model = _traverse(tmp_path), _model(tmp_path)
    expect = {"network": "amosnet", "input_size": 67, "input_norm": "none"}
    expect["weights"] = "random-init"
    base = {"model": "m", "weights": "random-init", "layers": ["conv5"], "dtype": "float32"}
    conf = {**base, "batch_size": 2, "channels_last": False, "expect": expect}
    extract_features(conf, {"model": model, "index": index}, tmp_path / "ok.h5")
    assert (tmp_path / "ok.h5").is_file()
    for key, value, shown in (
        ("input_norm", "lcn_colour", "input_norm 'none' (the config says 'lcn_colour')"),
        ("input_size", 127, "input_size 67 (the config says 127)"),
        ("weights", "trained:x", "weights 'random-init' (the config says 'trained:x')"),
    ):
        bad = {**conf, "expect": {**expect, key: value}}
        with pytest.raises(ValueError, match=re.escape(shown)) as err:
            extract_features(bad, {"model": model, "index": index}, tmp_path / f"{key}.h5")
        assert str(model) in str(err.value)
        assert not (tmp_path / f"{key}.h5").exists()
