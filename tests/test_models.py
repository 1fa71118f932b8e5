"""The config's models: weights labels, checks, and initial weights."""

import pytest

from vprscale.models import cnn_layers, cnn_models, weights_label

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
