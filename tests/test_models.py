"""The config's models: weights labels, checks, and initial weights."""

import pytest

from vprscale.deep.models import cnn_layers, cnn_models, weights_label

MODELS = {
    "fractal_caffenet": {"network": "caffenet", "train_on": "fractaldb"},
    "amosnet": {"network": "amosnet", "train_on": "synthetic_amos"},
    "amosnet_random": {"network": "amosnet"},
    "hybridnet": {
        "network": "hybridnet",
        "init_from": "fractal_caffenet",
        "init_layers": ["conv1", "conv2", "conv3", "conv4", "conv5"],
        "train_on": "synthetic_amos",
    },
    "caffenet": {"network": "caffenet", "caffemodel": "bvlc_reference_caffenet"},
    "hybrid_real": {
        "network": "hybridnet",
        "init_from": "caffenet",
        "init_layers": ["conv1"],
        "train_on": "synthetic_amos",
    },
}
CONFIG = {"models": MODELS, "fractals": {"fractaldb": {}}, "webcams": {"synthetic_amos": {}}}


def test_weights_labels_say_where_the_weights_came_from():
    labels = {name: weights_label(CONFIG, name) for name in MODELS}
    assert labels == {
        "fractal_caffenet": "fractal-pretrain",
        "amosnet": "trained:synthetic_amos",
        "amosnet_random": "random-init",
        "hybridnet": "fractal-pretrain+trained:synthetic_amos",
        "caffenet": "caffe:bvlc_reference_caffenet",
        "hybrid_real": "caffe:bvlc_reference_caffenet+trained:synthetic_amos",
    }


def test_init_from_cycles_are_refused():
    config = {
        "models": {
            "a": {"network": "amosnet", "init_from": "b", "init_layers": ["conv1"]},
            "b": {"network": "amosnet", "init_from": "a", "init_layers": ["conv1"]},
        }
    }
    with pytest.raises(ValueError, match="cycle"):
        weights_label(config, "a")


def test_cnn_models_and_layers_follow_the_config_and_the_papers_names():
    assert cnn_models(CONFIG) == list(MODELS)
    assert cnn_layers(CONFIG, "amosnet") == ["conv3", "conv4", "conv5", "conv6", "fc7", "fc8"]
    assert cnn_layers(CONFIG, "caffenet") == ["conv3", "conv4", "conv5", "fc6", "fc7", "fc8"]
    config = {**CONFIG, "cnn": {"models": ["caffenet"], "layers": ["conv5", "conv6"]}}
    assert cnn_models(config) == ["caffenet"]
    # the paper's "Conv6" column is fc6 for CaffeNet
    assert cnn_layers(config, "caffenet") == ["conv5", "fc6"]
    assert cnn_layers(config, "amosnet") == ["conv5", "conv6"]


def _caffenet_file(path, seed=0):
    """A full-size CaffeNet .caffemodel (new-style layers) with random blobs; returns them."""
    import numpy as np
    from test_caffemodel import layer, net

    from vprscale.deep.nets import build_network

    rng = np.random.default_rng(seed)
    model = build_network("caffenet", num_classes=1000, input_size=227)
    blobs, layers = {}, []
    for name in model.param_layers():
        mod = getattr(model, name)
        w = rng.standard_normal(tuple(mod.weight.shape)).astype(np.float32) * 0.01
        b = rng.standard_normal(tuple(mod.bias.shape)).astype(np.float32)
        blobs[name] = (w, b)
        layers.append(layer(name, "Convolution" if w.ndim == 4 else "InnerProduct", [w, b]))
    path.write_bytes(net(*layers))
    return blobs


def test_download_weights_checks_the_sha1_and_loads_into_a_trained_model(tmp_path, monkeypatch):
    import hashlib

    import torch

    from vprscale.datasets.registry import Download
    from vprscale.deep import models
    from vprscale.deep.models import fetch_weights, initial_model, model_conf

    src = tmp_path / "published.caffemodel"
    blobs = _caffenet_file(src)
    entry = {
        "network": "caffenet",
        "download": Download(src.as_uri(), "published.caffemodel"),
        "sha1": hashlib.sha1(src.read_bytes()).hexdigest(),
        "manual": "a test file",
    }
    monkeypatch.setitem(models.WEIGHT_FILES, "testnet", entry)
    out = fetch_weights("testnet", tmp_path / "resources/weights/testnet.caffemodel")
    assert out.read_bytes() == src.read_bytes()
    # a model trained from those weights takes every layer but fc8 (other class count)
    config = {"models": {"m": {"network": "caffenet", "caffemodel": str(out), "train_on": "x"}}}
    model = initial_model(model_conf(config, "m"), num_classes=7, caffemodel=out)
    assert torch.equal(model.conv5.weight, torch.from_numpy(blobs["conv5"][0]))
    assert torch.equal(model.fc7.bias, torch.from_numpy(blobs["fc7"][1]))
    assert model.fc8.out_features == 7
    # a wrong checksum moves the download aside and says what to do
    monkeypatch.setitem(models.WEIGHT_FILES, "testnet", {**entry, "sha1": "0" * 40})
    (tmp_path / "again").mkdir()
    with pytest.raises(ValueError, match=r"sha1 .* expected 0{40}; moved it aside"):
        fetch_weights("testnet", tmp_path / "again/testnet.caffemodel")
    assert not (tmp_path / "again/testnet.caffemodel").exists()


def test_init_model_writes_the_one_model_file_format_and_load_model_reads_it(tmp_path):
    import torch

    from vprscale.deep.models import init_model, load_model, model_conf
    from vprscale.deep.train.checkpoint import MODEL_FORMAT

    conf = model_conf(CONFIG, "amosnet_random")
    assert conf == {
        "model": "amosnet_random",
        "network": "amosnet",
        "seed": 0,
        "input_size": 227,
        "init": "caffe",
        "num_classes": None,
        "caffemodel": None,
        "init_from": None,
        "init_layers": [],
        "weights": "random-init",
    }
    conf["input_size"] = 67
    path = tmp_path / "model.pt"
    meta = init_model(conf, {}, str(path))
    # a control is its seed: the file holds its conf and the weights' digest, not the weights
    stored = torch.load(path, weights_only=True)
    assert set(stored) == {"format", "state_dict", "meta", "seeded"}
    assert stored["format"] == MODEL_FORMAT and stored["state_dict"] == {}
    assert stored["seeded"]["conf"] == conf and path.stat().st_size < 20_000
    from vprscale.deep.models import initial_model
    from vprscale.deep.train.checkpoint import read_model_file, state_dict_digest

    expected = initial_model(conf).state_dict()
    assert stored["seeded"]["sha256"] == state_dict_digest(expected)
    data = {**stored, "state_dict": read_model_file(path)[0]}
    assert all(torch.equal(data["state_dict"][k], v) for k, v in expected.items())
    assert data["meta"] == meta
    assert meta == {
        "model": "amosnet_random",
        "network": "amosnet",
        "num_classes": 2543,
        "input_size": 67,
        "input_scale": 1.0,
        "weights": "random-init",
    }
    model, loaded = load_model(path)
    assert loaded == meta
    for key, value in data["state_dict"].items():
        assert torch.equal(model.state_dict()[key], value)
    # the seed decides the weights: the same conf gives the same file's weights
    again = init_model(conf, {}, str(tmp_path / "again.pt"))
    assert again == meta
    other = read_model_file(tmp_path / "again.pt")[0]
    assert all(torch.equal(other[k], v) for k, v in data["state_dict"].items())
    # anything else is refused, naming the file and the format expected
    torch.save({"state_dict": data["state_dict"], "meta": meta}, tmp_path / "old.pt")
    with pytest.raises(ValueError, match=r"old.pt: not a vprscale model file: expected .*format"):
        load_model(tmp_path / "old.pt")
    torch.save({**stored, "meta": {"model": "x"}}, tmp_path / "nometa.pt")
    with pytest.raises(ValueError, match="nometa.pt: the model file does not say its network"):
        load_model(tmp_path / "nometa.pt")
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        load_model(tmp_path / "missing.pt")


def test_a_caffemodel_must_fill_every_layer_its_label_claims(tmp_path):
    """Issue 13.2: a file whose layer names match none of the network's loaded nothing and the
    model, still random, was labelled caffe:<file>. Now it fails, naming what is missing."""
    import numpy as np
    from test_caffemodel import layer, net

    from vprscale.deep.models import initial_model, model_conf
    from vprscale.deep.nets.caffemodel import CaffeModelError

    blobs = _caffenet_file(tmp_path / "full.caffemodel")
    renamed = tmp_path / "renamed.caffemodel"
    renamed.write_bytes(
        net(
            *[
                layer(f"my_{n}", "InnerProduct", [np.asarray(b) for b in v])
                for n, v in blobs.items()
            ]
        )
    )
    config = {"models": {"m": {"network": "caffenet", "caffemodel": str(renamed)}}}
    with pytest.raises(
        CaffeModelError, match=r"models\.m\.caffemodel: .* no weights for conv1, "
    ) as err:
        initial_model(model_conf(config, "m"), caffemodel=renamed)
    assert "my_conv1" in str(err.value) and "caffe:renamed claims every layer" in str(err.value)
    # a file with the conv layers only: fc6-fc8 would stay random, so it is refused too
    convs = tmp_path / "convs.caffemodel"
    convs.write_bytes(
        net(*[layer(n, "Convolution", list(v)) for n, v in blobs.items() if n.startswith("conv")])
    )
    with pytest.raises(CaffeModelError, match=r"no weights for fc6, fc7, fc8 "):
        initial_model(model_conf(config, "m"), caffemodel=convs)


def test_init_layers_must_name_layers_of_both_models(tmp_path):
    from vprscale.deep.models import init_model, initial_model, model_conf

    config = {
        "models": {
            "src": {"network": "caffenet", "input_size": 67},
            "dst": {
                "network": "hybridnet",
                "input_size": 67,
                "init_from": "src",
                "init_layers": ["conv1", "conv6"],
            },
        }
    }
    init_model(model_conf(config, "src"), {}, str(tmp_path / "src.pt"))
    with pytest.raises(ValueError, match=r"models\.dst\.init_layers: conv6 are not layers .* of "):
        initial_model(model_conf(config, "dst"), init_file=tmp_path / "src.pt")


def test_a_seeded_control_is_rebuilt_bit_for_bit_and_checked(tmp_path):
    """Issue 16.4: a random-init control's file is its conf and the weights' sha256 (2 kB, not
    a paper-sized fc8's 90 MB); reading it rebuilds the very weights, leaves torch's global
    generator as it was, works from several threads at once, and names the file when the
    rebuilt weights are not the ones written."""
    import threading

    import torch

    from vprscale.deep.models import init_model, initial_model, load_model, model_conf
    from vprscale.deep.train.checkpoint import read_model_file

    config = {"models": {"c": {"network": "amosnet", "input_size": 67, "seed": 3}}}
    conf = model_conf(config, "c")
    path = tmp_path / "model.pt"
    init_model(conf, {}, str(path))
    expected = initial_model(conf).state_dict()
    torch.manual_seed(123)
    before = torch.get_rng_state()
    model, _ = load_model(path)
    assert torch.equal(torch.get_rng_state(), before)  # the global generator is untouched
    assert all(torch.equal(model.state_dict()[k], v) for k, v in expected.items())
    results = [None] * 4

    def read(i):
        results[i] = read_model_file(path)[0]

    threads = [threading.Thread(target=read, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert all(all(torch.equal(r[k], v) for k, v in expected.items()) for r in results)
    # a file whose seed no longer gives its weights is refused by name, never used
    data = torch.load(path, weights_only=True)
    data["seeded"]["conf"]["seed"] = 4
    torch.save(data, tmp_path / "drifted.pt")
    with pytest.raises(ValueError, match=r"drifted.pt: a seeded model file .*sha256 mismatch"):
        load_model(tmp_path / "drifted.pt")
    # a model with weights from a file (init_from) stores its weights as before
    trained = {"models": {"c": {"network": "amosnet", "input_size": 67, "seed": 3},
                          "d": {"network": "amosnet", "input_size": 67, "init_from": "c",
                                "init_layers": ["conv1"]}}}  # fmt: skip
    init_model(model_conf(trained, "d"), {"init": str(path)}, str(tmp_path / "d.pt"))
    stored = torch.load(tmp_path / "d.pt", weights_only=True)
    assert "seeded" not in stored and stored["state_dict"]
