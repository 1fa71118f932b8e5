"""Tests of ``train.loss: supcon``: the supervised contrastive objective over conv place
descriptors (vprscale.deep.train.losses), its batches of whole places (PlaceBatchSampler), and a
training run with it on test_train's tiny store."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from test_train import make_store, train_tf, val_tf
from torch import nn

from vprscale.deep import train as T
from vprscale.deep.nets import build_network, extract_features
from vprscale.deep.train.checkpoint import read_model_file
from vprscale.encoders.pooling import multiscale_pool


class TapNet(nn.Module):
    """A tiny network laid out as vprscale's: named children in order, ``taps`` of its layers."""

    taps = {"conv1": "relu1", "conv2": "relu2", "fc": "fc"}

    def __init__(self, n_classes: int = 4):
        super().__init__()
        self.conf = {"name": "tap"}
        self.conv1 = nn.Conv2d(3, 8, 5, stride=2)
        self.relu1 = nn.ReLU()
        self.conv2 = nn.Conv2d(8, 16, 3, stride=1)
        self.relu2 = nn.ReLU()
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.flatten = nn.Flatten()
        self.fc = nn.Linear(16, n_classes)

    def forward(self, x):
        for child in self.children():
            x = child(x)
        return x


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return make_store(tmp_path_factory.mktemp("store"))


# ---- the loss, by hand


def test_supcon_loss_equals_the_formula_on_a_hand_made_batch():
    z = torch.tensor([[1.0, 0.0], [0.6, 0.8], [0.0, 1.0], [-1.0, 0.0]])
    y = torch.tensor([0, 0, 1, 1])
    t = 0.5
    sim = (z @ z.T / t).numpy()
    expected = []
    for i in range(4):
        others = [j for j in range(4) if j != i]
        log_den = math.log(sum(math.exp(sim[i, j]) for j in others))
        positives = [j for j in others if y[j] == y[i]]
        expected.append(-np.mean([sim[i, j] - log_den for j in positives]))
    got = T.SupConLoss(t)(z, y)
    assert got.item() == pytest.approx(float(np.mean(expected)), rel=1e-6)
    # anchors without a positive are left out of the mean; a batch with none is refused
    y3 = torch.tensor([0, 0, 1, 2])
    part = T.SupConLoss(t)(z, y3).item()
    assert part == pytest.approx(float(np.mean(expected[:2])), rel=1e-6)
    with pytest.raises(ValueError, match="no sample of the batch has a positive"):
        T.SupConLoss(t)(z, torch.arange(4))


def test_supcon_loss_falls_as_a_place_pair_comes_together():
    y = torch.tensor([0, 0, 1, 1])
    far = torch.nn.functional.normalize(torch.tensor([[1.0, 0], [0, 1], [1, 0.1], [0.1, 1]]), dim=1)
    near = torch.nn.functional.normalize(
        torch.tensor([[1.0, 0], [1, 0.1], [0, 1], [0.1, 1]]), dim=1
    )
    assert T.SupConLoss(0.1)(near, y) < T.SupConLoss(0.1)(far, y)


# ---- the descriptor


def test_place_descriptor_is_the_benchmarks_multiscale_pooling():
    torch.manual_seed(0)
    net = build_network("amosnet", num_classes=5, input_size=127, init="kaiming")
    x = torch.randn(2, 3, 127, 127)
    got = T.PlaceDescriptor(net, "conv5")(x).detach().numpy()
    maps = extract_features(net, x, ["conv5"])["conv5"].numpy()
    want = multiscale_pool(maps)
    want /= np.linalg.norm(want, axis=1, keepdims=True)
    assert got.shape == (2, 256 * 30)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)


def test_place_descriptor_refuses_fc_and_unknown_layers():
    net = TapNet()
    with pytest.raises(ValueError, match="must be a conv layer"):
        T.PlaceDescriptor(net, "fc")
    with pytest.raises(ValueError, match="'conv9' is not a layer"):
        T.PlaceDescriptor(net, "conv9")


# ---- the batches


def test_place_batches_hold_whole_places_and_depend_on_seed_and_iteration_only():
    labels = np.repeat(np.arange(6), [5, 4, 3, 2, 2, 6])
    a = T.PlaceBatchSampler(labels, 8, 2, seed=3, iterations_per_epoch=5, total_iterations=20)
    b = T.PlaceBatchSampler(labels, 8, 2, seed=3, iterations_per_epoch=5, total_iterations=20)
    for it in (0, 7, 19):
        batch = a.rank_batch(it)
        assert batch == b.rank_batch(it)  # a fresh sampler: no replay of the stream
        items = [i for i, _ in batch]
        assert [p for _, p in batch] == list(range(it * 8, it * 8 + 8))
        places = [labels[items[j : j + 2]] for j in range(0, 8, 2)]
        assert all(p[0] == p[1] for p in places)  # two images of one camera
        assert len({int(p[0]) for p in places}) == 4  # four distinct cameras
        assert all(items[j] != items[j + 1] for j in range(0, 8, 2))  # two different images
    other = T.PlaceBatchSampler(labels, 8, 2, seed=4, iterations_per_epoch=5, total_iterations=20)
    assert other.rank_batch(0) != a.rank_batch(0)
    a.set_epoch(1)
    assert list(a) == [a.rank_batch(i) for i in range(5, 10)]


def test_world_batches_take_whole_streets_before_the_next():
    """batch_by world: 8 cameras on 2 streets of 4; a batch of 4 places is one street, of 6 one
    street and 2 cameras of the other; still whole places, from (seed, iteration) alone."""
    labels = np.repeat(np.arange(8), 3)
    groups = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    streets = set()
    for it in range(6):
        batch = T.PlaceBatchSampler(labels, 8, 2, 5, 5, 10, groups=groups).rank_batch(it)
        places = [int(labels[i]) for i, _ in batch[::2]]
        assert len(set(places)) == 4 and len({int(groups[p]) for p in places}) == 1
        assert all(
            labels[a] == labels[b] for (a, _), (b, _) in zip(batch[::2], batch[1::2], strict=True)
        )
        streets.add(int(groups[places[0]]))
        again = T.PlaceBatchSampler(labels, 8, 2, 5, 5, 10, groups=groups).rank_batch(it)
        assert again == batch
    assert streets == {0, 1}  # streets in a random order
    wide = T.PlaceBatchSampler(labels, 12, 2, 5, 5, 10, groups=groups).rank_batch(3)
    places = [int(labels[i]) for i, _ in wide[::2]]
    assert len(set(places)) == 6
    counts = sorted(np.bincount(groups[places], minlength=2))
    assert counts == [2, 4]  # one whole street, then two of the next
    anywhere = T.PlaceBatchSampler(labels, 8, 2, 5, 5, 10)
    mixed = [len({int(groups[labels[i]]) for i, _ in anywhere.rank_batch(it)}) for it in range(10)]
    assert max(mixed) == 2  # without groups, batches mix the streets
    with pytest.raises(ValueError, match="2 groups for 8 classes"):
        T.PlaceBatchSampler(labels, 8, 2, 5, 5, 10, groups=groups[:2])


def test_camera_groups_read_the_streets_from_the_archive_manifest(tmp_path):
    import json
    from types import SimpleNamespace

    store = SimpleNamespace(cameras=["00000003", "00000001", "00000007"], root=tmp_path)
    manifest = tmp_path / "manifest.json"
    manifest.write_text(json.dumps({"worlds": {"00000001": 9, "00000003": 5, "00000007": 9}}))
    assert T.camera_groups(manifest, store).tolist() == [0, 1, 1]
    manifest.write_text(json.dumps({"cameras": {}}))
    with pytest.raises(ValueError, match=f"{manifest}: no 'worlds'.*cameras_per_world > 1"):
        T.camera_groups(manifest, store)
    manifest.write_text(json.dumps({"worlds": {"00000001": 9}}))
    with pytest.raises(ValueError, match="no street for camera.*00000003, 00000007"):
        T.camera_groups(manifest, store)
    with pytest.raises(ValueError, match="needs the archive's manifest.json"):
        T.camera_groups(None, store)


def test_place_batches_split_over_ranks_by_whole_places():
    labels = np.repeat(np.arange(5), 4)
    whole = T.PlaceBatchSampler(labels, 6, 2, 0, 5, 10).global_batch(2)
    r0 = T.PlaceBatchSampler(labels, 6, 2, 0, 5, 10, num_replicas=2, rank=0).rank_batch(2)
    r1 = T.PlaceBatchSampler(labels, 6, 2, 0, 5, 10, num_replicas=2, rank=1).rank_batch(2)
    assert r0 == whole[0:2] + whole[4:6] and r1 == whole[2:4]


@pytest.mark.parametrize(
    "conf, message",
    [
        ({"loss": "triplet"}, "train.loss must be one of softmax, supcon"),
        ({"loss": "supcon", "batch_size": 7}, "must be a multiple of train.supcon"),
        ({"supcon": {"temperature": 0}}, "temperature must be positive"),
        ({"supcon": {"images_per_place": 1}}, "images_per_place must be at least 2"),
        ({"supcon": {"margin": 1}}, "unknown key margin"),
        ({"supcon": {"batch_by": "street"}}, "batch_by must be one of place, world, got 'street'"),
    ],
)
def test_supcon_conf_errors_name_the_key(conf, message):
    with pytest.raises(ValueError, match=message):
        T.merge_conf(conf)


def test_supcon_defaults_and_softmax_is_the_default():
    conf = T.merge_conf({"supcon": {"temperature": 0.2}})
    assert conf["loss"] == "softmax"
    assert conf["supcon"] == {
        "temperature": 0.2,
        "images_per_place": 2,
        "layer": "conv5",
        "batch_by": "place",
    }


# ---- a run


def test_a_supcon_run_trains_the_layers_up_to_its_descriptor_only(store, tmp_path):
    conf = T.merge_conf(
        {
            "iterations": 12,
            "batch_size": 8,
            "val_every": 6,
            "checkpoint_every": 6,
            "lr": 0.05,
            "loss": "supcon",
            "supcon": {"layer": "conv1", "temperature": 0.2},
        }
    )
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        T.seed_everything(0)
        model = TapNet()
        start = {k: v.clone() for k, v in model.state_dict().items()}
        summary = T.train(conf, model, store, tmp_path / "run", train_tf, val_tf)
    finally:
        torch.set_num_threads(threads)
    final, meta = read_model_file(tmp_path / "run" / "model.pt")
    assert not torch.equal(final["conv1.weight"], start["conv1.weight"])  # trained
    for name in ("conv2.weight", "conv2.bias", "fc.weight", "fc.bias"):  # after conv1: as built
        assert torch.equal(final[name], start[name]), name
    rows = T.read_history(tmp_path / "run" / "history.csv")
    assert [r["iteration"] for r in rows] == [6, 12]
    for r in rows:  # no class scores: no top-1 and no val loss; the loss itself is finite
        assert math.isnan(r["train_top1"]) and math.isnan(r["val_top1"])
        assert math.isnan(r["val_loss"]) and math.isfinite(r["train_loss"])
    assert math.isnan(summary["val_top1"])
    # the loss descends on this easy store (colour-coded cameras): the first epoch's mean loss
    # is above the last's
    assert rows[-1]["train_loss"] < rows[0]["train_loss"]


def test_a_world_batch_run_needs_its_streets_and_trains_with_them(store, tmp_path):
    conf = T.merge_conf(
        {
            "iterations": 4,
            "batch_size": 4,
            "val_every": 4,
            "checkpoint_every": 4,
            "loss": "supcon",
            "supcon": {"layer": "conv1", "batch_by": "world"},
        }
    )
    with pytest.raises(ValueError, match="batch_by is 'world' but no groups were given"):
        T.train(conf, TapNet(), store, tmp_path / "none", train_tf, val_tf)
    assert not (tmp_path / "none" / "model.pt").exists()
    from vprscale.deep.store import read_store

    groups = np.arange(read_store(store).n_classes) // 2  # two cameras a street
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        T.seed_everything(0)
        T.train(conf, TapNet(), store, tmp_path / "run", train_tf, val_tf, groups=groups)
    finally:
        torch.set_num_threads(threads)
    assert (tmp_path / "run" / "model.pt").is_file()


def test_a_supcon_run_resumed_equals_the_uninterrupted_one(store, tmp_path):
    base = {
        "batch_size": 8,
        "val_every": 4,
        "checkpoint_every": 4,
        "lr": 0.05,
        "loss": "supcon",
        "supcon": {"layer": "conv2"},
    }
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        T.seed_everything(0)
        whole = TapNet()
        T.train(T.merge_conf({**base, "iterations": 8}), whole, store, tmp_path / "a", train_tf,
                val_tf, keep_checkpoint=True)  # fmt: skip
        T.seed_everything(0)
        part = TapNet()
        T.train(T.merge_conf({**base, "iterations": 4}), part, store, tmp_path / "b", train_tf,
                val_tf, keep_checkpoint=True)  # fmt: skip
        (tmp_path / "b" / "model.pt").unlink()  # as if killed after the checkpoint at 4
        T.seed_everything(0)
        resumed = TapNet()
        T.train(T.merge_conf({**base, "iterations": 8}), resumed, store, tmp_path / "b",
                train_tf, val_tf)  # fmt: skip
    finally:
        torch.set_num_threads(threads)
    a, _ = read_model_file(tmp_path / "a" / "model.pt")
    b, _ = read_model_file(tmp_path / "b" / "model.pt")
    for name in a:
        assert torch.equal(a[name], b[name]), name


# ---- the config: its own name and weights label, never the paper's models


def _config(**amosnet_train):
    import yaml
    from test_workflow import REPO

    config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    config["models"]["amosnet_supcon"] = {
        **config["models"]["amosnet"],
        "train": {"loss": "supcon", "batch_size": 24},
    }
    if amosnet_train:
        config["models"]["amosnet"]["train"] = amosnet_train
    return config


def test_a_supcon_model_says_so_in_its_weights_label():
    from vprscale.deep.models import check_models, weights_label

    config = _config()
    check_models(config)
    assert weights_label(config, "amosnet_supcon") == "trained-supcon:synthetic_amos"
    assert weights_label(config, "amosnet") == "trained:synthetic_amos"
    assert weights_label(config, "amosnet_random") == "random-init"


def test_the_paper_models_are_refused_another_loss():
    from vprscale.deep.models import check_models

    with pytest.raises(ValueError, match=r"models\.amosnet\.train\.loss: 'supcon'.*paper's model"):
        check_models(_config(loss="supcon"))
