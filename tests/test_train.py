"""Tests of vprscale.deep.train on a tiny curated store (4 classes x 10 colour-coded 32x32 JPEGs).

The kill-and-resume and DDP tests run training in subprocesses through this file's ``main()``
(``python tests/test_train.py ...``, and the same under torchrun), with one torch thread, so
that the runs they compare execute the same code with the same thread count.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from torch import nn

from vprscale.deep import train as T
from vprscale.deep.store import StoreItem, read_store, write_store
from vprscale.deep.train.checkpoint import MODEL_FORMAT, read_model_file
from vprscale.io import write_image

N_CLASSES, PER_CLASS, N_VAL, SIZE = 4, 10, 2, 32
THIS = Path(__file__).resolve()
COLOURS = [(220, 40, 40), (40, 200, 40), (40, 40, 220), (220, 220, 40)]


def make_store(root: Path) -> Path:
    """A curated store: class c is camera c, a colour plus a class-specific stripe pattern."""
    rng = np.random.default_rng(0)
    items = []
    for c in range(N_CLASSES):
        for i in range(PER_CLASS):
            img = np.empty((SIZE, SIZE, 3), np.int64)
            img[:] = COLOURS[c]
            img[:, :: c + 2] //= 2  # stripes with a class-specific period
            img += rng.integers(-40, 40, img.shape)
            rel = f"cam{c}/{i:03d}.jpg"
            write_image(root / rel, np.clip(img, 0, 255).astype(np.uint8))
            split = "val" if i < N_VAL else "train"
            items.append(StoreItem(rel, f"cam{c}", c, split, "synthetic", f"2017-01-{i + 1:02d}"))
    meta = {
        "kind": "curated",
        "size": SIZE,
        "n_classes": N_CLASSES,
        "n_train": N_CLASSES * (PER_CLASS - N_VAL),
        "n_val": N_CLASSES * N_VAL,
    }
    write_store(root, items, meta)
    return root


def to_tensor(img: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(img).permute(2, 0, 1).float().div(255.0).sub(0.5)


def train_tf(img: np.ndarray, rng: np.random.Generator) -> torch.Tensor:
    """Random 28x28 crop, mirror and brightness: every draw comes from ``rng``."""
    y, x = rng.integers(0, 5, 2)
    out = to_tensor(img[y : y + 28, x : x + 28])
    if rng.random() < 0.5:
        out = out.flip(2)
    return out * float(rng.uniform(0.8, 1.2))


def val_tf(img: np.ndarray, rng: np.random.Generator) -> torch.Tensor:
    return to_tensor(img[2:30, 2:30])


def slow_train_tf(img, rng):
    time.sleep(0.01)
    return train_tf(img, rng)


class TinyNet(nn.Module):
    def __init__(self, n_classes: int = N_CLASSES, dropout: float = 0.0):
        super().__init__()
        self.conf = {"name": "tiny", "dropout": dropout}
        self.conv1 = nn.Conv2d(3, 8, 5, stride=2)
        self.conv2 = nn.Conv2d(8, 16, 3, stride=2)
        self.drop = nn.Dropout(dropout)
        self.fc = nn.Linear(16, n_classes)

    def forward(self, x):
        x = torch.relu(self.conv2(torch.relu(self.conv1(x))))
        return self.fc(self.drop(x.mean((2, 3))))


FAST = {"iterations": 40, "batch_size": 8, "val_every": 10, "checkpoint_every": 20, "lr": 0.05}


def run(conf, store, out, dropout=0.0, **kwargs):
    """Seed, build the model, train; return (model, summary)."""
    conf = T.merge_conf({**FAST, **conf})
    T.seed_everything(conf["seed"])
    model = TinyNet(dropout=dropout)
    summary = T.train(conf, model, store, out, train_tf, val_tf, **kwargs)
    return model, summary


def weights(path) -> dict:
    return read_model_file(path)[0]


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One torch thread: the tiny net is faster so, and two threads on two busy cores stall."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    return make_store(tmp_path_factory.mktemp("store"))


@pytest.fixture(scope="module")
def trained(store, tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "model"
    model, summary = run({}, store, out)
    return out, model, summary


# ---- conf and store


def test_conf_defaults_match_the_paper():
    conf = T.merge_conf({})
    assert conf == T.DEFAULT_TRAIN_CONF
    assert (conf["lr"], conf["lr_step"], conf["gamma"]) == (0.01, 60_000, 0.1)
    assert (conf["momentum"], conf["weight_decay"], conf["batch_size"]) == (0.9, 0.005, 50)
    assert conf["iterations"] == 120_000
    assert T.merge_conf({"iterations": 10.0})["iterations"] == 10


@pytest.mark.parametrize(
    "key, value",
    [
        ("lr", 0),
        ("lr", "0.01"),
        ("iterations", 0),
        ("iterations", 1.5),
        ("batch_size", True),
        ("momentum", 1.0),
        ("gamma", -0.1),
        ("weight_decay", -1),
        ("weight_decay", float("nan")),
        ("val_every", 0),
        ("checkpoint_every", None),
        ("amp", "yes"),
        ("amp_dtype", "float8"),
        ("channels_last", 1),
        ("seed", -1),
        ("learning_rate", 0.1),
    ],
)
def test_conf_validation_names_the_key(key, value):
    with pytest.raises(ValueError, match=key):
        T.merge_conf({key: value})


def test_store_without_store_json_is_refused(tmp_path, store):
    (tmp_path / "manifest.csv").write_text((store / "manifest.csv").read_text())
    with pytest.raises(ValueError, match="incomplete or not a curated store"):
        read_store(tmp_path)
    with pytest.raises(ValueError, match="incomplete or not a curated store"):
        T.train(T.merge_conf(FAST), TinyNet(), tmp_path, tmp_path / "out", train_tf, val_tf)
    assert not (tmp_path / "out").exists()
    (tmp_path / "store.json").write_text(json.dumps({"kind": "webcams"}))
    with pytest.raises(ValueError, match="not a curated store"):
        read_store(tmp_path)


def _broken(store: Path, tmp: Path, line: int, column: str, value: str) -> Path:
    """A copy of ``store`` in ``tmp`` with ``column`` of manifest line ``line`` (1 = header)
    replaced by ``value``."""
    for name in ("store.json", "classes.csv"):
        (tmp / name).write_text((store / name).read_text())
    rows = list(csv.reader(open(store / "manifest.csv", newline="")))
    header = rows[0]
    for row in rows[1:]:
        (tmp / row[0]).parent.mkdir(parents=True, exist_ok=True)
        (tmp / row[0]).write_bytes((store / row[0]).read_bytes())
    rows[line - 1][header.index(column)] = value
    with open(tmp / "manifest.csv", "w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    return tmp


@pytest.mark.parametrize(
    "column, value, message",
    [
        ("class_index", "4", "class_index 4 outside 0..3"),
        ("class_index", "two", "not an integer"),
        ("split", "test", "split 'test'"),
        ("image", "cam0/missing.jpg", "does not exist"),
        ("image", "../outside.jpg", "not a path inside the store"),
    ],
)
def test_bad_manifest_line_is_named(tmp_path, store, column, value, message):
    broken = _broken(store, tmp_path, 5, column, value)
    with pytest.raises(ValueError, match=rf"manifest.csv: row at line 5 .*{message}"):
        read_store(broken)


def test_manifest_counts_must_match_store_json(tmp_path, store):
    broken = _broken(store, tmp_path, 2, "split", "train")  # one val image becomes train
    with pytest.raises(ValueError, match="n_train"):
        read_store(broken)


# ---- data order and augmentation


def test_stream_sampler_is_a_function_of_seed_and_iteration():
    def batches(seed, world, rank, epoch, start=None):
        s = T.StreamBatchSampler(10, 6, seed, 4, 10, world, rank)
        s.set_epoch(epoch, start)
        return list(s)

    single = batches(0, 1, 0, 1)
    assert len(single) == 4 and all(len(b) == 6 for b in single)
    # every pass over the 10 items is a permutation: positions 0..59 = 6 passes
    full = [p for e in range(3) for b in batches(0, 1, 0, e) for p in b]
    assert len(full) == 60 and [p for _, p in full] == list(range(60))
    for k in range(6):
        assert sorted(i for i, p in full if p // 10 == k) == list(range(10))
    # last epoch is short (iterations 8, 9 of 10)
    assert len(batches(0, 1, 0, 2)) == 2
    # two ranks: the union of their slots of each batch is the single-process batch
    r0, r1 = batches(0, 2, 0, 1), batches(0, 2, 1, 1)
    for b, a0, a1 in zip(single, r0, r1, strict=True):
        assert sorted(a0 + a1, key=lambda t: t[1]) == b
    # resuming inside the epoch yields the rest; other seeds give another order
    assert batches(0, 1, 0, 1, start=6) == single[2:]
    assert batches(0, 1, 0, 1) == single
    assert batches(1, 1, 0, 1) != single
    with pytest.raises(ValueError, match="outside epoch"):
        batches(0, 1, 0, 1, start=9)
    # 50 on 4 ranks: 13 + 13 + 12 + 12
    sizes = [len(T.StreamBatchSampler(100, 50, 0, 5, 5, 4, r).rank_batch(0)) for r in range(4)]
    assert sizes == [13, 13, 12, 12]


def test_a_cpu_job_of_two_threads_loads_in_process():
    """loader_workers: on a GPU every core but one loads; on the CPU up to 2 threads none (a
    worker competes with the training threads; the loader's output is the same either way)."""
    assert [T.loader_workers(n, cuda=False) for n in (1, 2, 3, 4)] == [0, 0, 2, 3]
    assert [T.loader_workers(n, cuda=True) for n in (1, 2, 4)] == [0, 1, 3]


def test_loader_output_does_not_depend_on_workers(store):
    ds = T.StoreDataset(read_store(store), "train", train_tf, seed=3)
    results = []
    for workers in (0, 2):
        sampler = T.StreamBatchSampler(len(ds), 8, 3, 5, 5)
        sampler.set_epoch(0)
        loader = T.make_loader(ds, sampler, num_workers=workers)
        results.append([(x.clone(), y.clone()) for x, y in loader])
        del loader
    assert len(results[0]) == 5
    for (x0, y0), (x1, y1) in zip(*results, strict=True):
        assert torch.equal(x0, x1) and torch.equal(y0, y1)
    assert not torch.equal(results[0][0][0], results[0][1][0])


# ---- training


def test_train_one_epoch_and_evaluate_with_autocast_and_scaler():
    """The AMP code path (CUDA in real runs) on CPU: bfloat16 autocast and a GradScaler."""
    torch.manual_seed(0)
    model = TinyNet()
    before = model.fc.weight.detach().clone()
    optimizer = T.build_optimizer(model, T.merge_conf(FAST))
    scheduler = torch.optim.lr_scheduler.StepLR(optimizer, 3, 0.1)
    gen = torch.Generator().manual_seed(0)
    batches = [(torch.randn(6, 3, 28, 28, generator=gen), torch.arange(6) % 4) for _ in range(4)]
    out = T.train_one_epoch(
        model, nn.CrossEntropyLoss(), optimizer, scheduler, batches, torch.device("cpu"),
        start_iteration=10, scaler=torch.amp.GradScaler("cpu"), amp_dtype=torch.bfloat16,
        channels_last=True, num_classes=N_CLASSES,
    )  # fmt: skip
    assert out["iteration"] == 14 and out["images"] == 24 and math.isfinite(out["loss"])
    assert 0 <= out["top1"] <= 1 and out["lr"] == pytest.approx(0.005)  # 4th step: lr / 10
    assert not torch.equal(before, model.fc.weight)
    val = T.evaluate(
        model, nn.CrossEntropyLoss(), batches, torch.device("cpu"), amp_dtype=torch.bfloat16
    )
    assert val["count"] == 24 and math.isfinite(val["loss"]) and 0 <= val["top1"] <= 1
    assert math.isnan(T.evaluate(model, nn.CrossEntropyLoss(), [], torch.device("cpu"))["loss"])
    with pytest.raises(ValueError, match="3 outputs but the store 4 classes"):
        T.train_one_epoch(
            TinyNet(3), nn.CrossEntropyLoss(), optimizer, scheduler, batches,
            torch.device("cpu"), num_classes=N_CLASSES,
        )  # fmt: skip


def test_training_learns_and_writes_its_outputs(trained, store):
    out, model, summary = trained
    rows = T.read_history(out / "history.csv")
    assert list(rows[0]) == list(T.HISTORY_COLUMNS)
    assert [r["iteration"] for r in rows] == [10, 20, 30, 40]
    assert [r["epoch"] for r in rows] == [0, 1, 2, 3]
    assert rows[-1]["train_loss"] < rows[0]["train_loss"] < math.log(N_CLASSES) + 0.5
    assert rows[-1]["val_top1"] > 0.5  # chance is 0.25
    assert all(r["lr"] == 0.05 and r["images_per_s"] > 0 for r in rows)
    assert (out / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    config = yaml.safe_load((out / "config.yaml").read_text())
    assert config["train"] == T.merge_conf(FAST) and config["seed"] == 0
    assert "git_revision" in config and config["world_size"] == 1
    assert config["store"]["n_classes"] == N_CLASSES and config["model_conf"]["name"] == "tiny"
    final = torch.load(out / "model.pt", weights_only=True)
    assert final["format"] == MODEL_FORMAT and set(final) == {"format", "state_dict", "meta"}
    meta = final["meta"]
    assert meta["num_classes"] == N_CLASSES and meta["classes"] == [
        "cam0",
        "cam1",
        "cam2",
        "cam3",
    ]
    assert meta["model_conf"] == model.conf and meta["summary"]["iterations"] == 40
    assert meta["summary"]["val_top1"] == summary["val_top1"] == rows[-1]["val_top1"]
    for k, v in model.state_dict().items():
        assert torch.equal(final["state_dict"][k], v)
    # the checkpoint is crash recovery only: removed once model.pt is written
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["config.yaml", "curves.png", "history.csv", "model.pt", "places.csv"]
    )
    # a finished run is not redone: its summary comes back and its weights are loaded
    again = TinyNet()
    again_summary = T.train(T.merge_conf(FAST), again, store, out, train_tf, val_tf)
    assert again_summary["seconds"] == summary["seconds"]
    assert torch.equal(again.fc.weight, model.fc.weight)


def test_same_seed_same_weights_other_seed_other_weights(trained, store, tmp_path):
    _, reference, _ = trained
    same, _ = run({}, store, tmp_path / "same")
    other, _ = run({"iterations": 10, "seed": 1}, store, tmp_path / "other")
    same_state = same.state_dict()
    for name, a in reference.state_dict().items():
        assert torch.equal(a, same_state[name]), name
    assert not torch.equal(reference.fc.weight, other.fc.weight)


def test_lr_schedule_steps_over_iterations(store, tmp_path):
    warnings = []
    handler = logging.Handler(logging.WARNING)
    handler.emit = lambda record: warnings.append(record.getMessage())
    T.logger.addHandler(handler)
    try:
        conf = {"iterations": 12, "val_every": 4, "lr_step": 5, "gamma": 0.5}
        model, _ = run(
            {**conf, "amp": True, "channels_last": True},
            store,
            tmp_path / "o",
            keep_checkpoint=True,
        )
    finally:
        T.logger.removeHandler(handler)
    assert any("amp is ignored on cpu" in w for w in warnings)
    assert model.conv1.weight.is_contiguous(memory_format=torch.channels_last)
    rows = T.read_history(tmp_path / "o" / "history.csv")
    # lr of the last step of each epoch: iterations 3, 7, 11 (0-based) -> 0.05 * 0.5 ** (i // 5)
    assert [r["lr"] for r in rows] == [0.05, 0.025, 0.0125]
    # biases: twice the lr (Caffe's lr_mult 2) and no weight decay
    ckpt = torch.load(tmp_path / "o" / "checkpoint.pt", weights_only=True)
    weights_group, bias_group = ckpt["optimizer"]["param_groups"]
    assert bias_group["lr"] == 2 * weights_group["lr"] == 2 * 0.05 * 0.5**2
    assert (weights_group["weight_decay"], bias_group["weight_decay"]) == (0.005, 0.0)


def test_resume_refuses_changed_results_and_extends(store, tmp_path):
    out = tmp_path / "out"
    first, _ = run(
        {"iterations": 8, "checkpoint_every": 4, "val_every": 4}, store, out, keep_checkpoint=True
    )
    ckpt = torch.load(out / "checkpoint.pt", weights_only=True)
    assert ckpt["iteration"] == 8 and ckpt["conf"] == T.merge_conf(
        {**FAST, "iterations": 8, "checkpoint_every": 4, "val_every": 4}
    )
    assert {"model", "optimizer", "scheduler", "rng", "epoch", "history"} <= set(ckpt)
    for a, b in zip(first.state_dict().values(), ckpt["model"].values(), strict=True):
        assert torch.equal(a, b)
    (out / "model.pt").unlink()
    for changed in ({"lr": 0.1}, {"seed": 5}, {"momentum": 0.5, "weight_decay": 0.0}):
        conf = {"iterations": 8, "checkpoint_every": 4, "val_every": 4, **changed}
        with pytest.raises(ValueError, match=f"different {', '.join(changed)}"):
            run(conf, store, out)
    with pytest.raises(ValueError, match="beyond train.iterations 6"):
        run({"iterations": 6, "checkpoint_every": 4, "val_every": 4}, store, out)
    # extending a finished run to 16 iterations equals training 16 at once
    extended, summary = run(
        {"iterations": 16, "checkpoint_every": 4, "val_every": 4}, store, out, keep_checkpoint=True
    )
    assert summary["resumed_from"] == 8
    straight, _ = run({"iterations": 16, "val_every": 4}, store, tmp_path / "straight")
    for a, b in zip(extended.state_dict().values(), straight.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    # resume=False starts again and forgets the old outputs
    _, fresh = run({"iterations": 4, "val_every": 4, "lr": 0.1}, store, out, resume=False)
    assert fresh["resumed_from"] is None
    assert len(T.read_history(out / "history.csv")) == 1


def test_pipeline_runs_move_a_checkpoint_of_other_settings_or_inputs_aside(store, tmp_path):
    """With ``inputs`` (the train_model rule), a checkpoint of other settings or other inputs is
    stale: moved aside and trained afresh, where a library run would refuse it."""
    out, conf = tmp_path / "out", {"iterations": 8, "checkpoint_every": 4, "val_every": 4}
    stale = out / "checkpoint.pt.stale"
    keep = {"keep_checkpoint": True}  # a checkpoint to decide on (a finished run removes it)
    run(conf, store, out, inputs={"files": "a"}, **keep)
    assert json.loads((out / "train_inputs.json").read_text()) == {"files": "a"}
    (out / "model.pt").unlink()
    _, summary = run({**conf, "iterations": 12}, store, out, inputs={"files": "a"}, **keep)
    assert summary["resumed_from"] == 8 and not stale.exists()  # same inputs: resumed
    (out / "model.pt").unlink()
    _, summary = run({**conf, "iterations": 12}, store, out, inputs={"files": "b"}, **keep)
    assert summary["resumed_from"] is None and stale.is_file()  # other inputs: afresh
    assert json.loads((out / "train_inputs.json").read_text()) == {"files": "b"}
    stale.unlink()
    (out / "model.pt").unlink()
    _, summary = run(
        {**conf, "iterations": 12, "lr": 0.1}, store, out, inputs={"files": "b"}, **keep
    )
    assert summary["resumed_from"] is None and stale.is_file()  # other settings: afresh
    assert T.read_history(out / "history.csv")[-1]["lr"] == 0.1


def test_a_forced_retrain_trains_afresh_and_other_code_is_not_resumed(store, tmp_path, monkeypatch):
    """Issue 13.3: a finished run's final checkpoint is not crash recovery. Deleting model.pt (or
    --forcerun train_model, which deletes it) trains again from the start, and a checkpoint of
    other training code is not resumed either; both are moved aside, never deleted."""
    from vprscale.deep.train import checkpoint

    out, conf = tmp_path / "out", {"iterations": 8, "checkpoint_every": 4, "val_every": 4}
    stale = out / "checkpoint.pt.stale"
    keep = {"keep_checkpoint": True}  # the final checkpoint kept, as runs before removal did
    first, _ = run(conf, store, out, inputs={"files": "a"}, **keep)
    assert (
        torch.load(out / "checkpoint.pt", weights_only=True)["code"] == checkpoint.training_code()
    )
    (out / "model.pt").unlink()
    again, summary = run(conf, store, out, inputs={"files": "a"}, **keep)
    assert summary["resumed_from"] is None and stale.is_file()
    assert len(T.read_history(out / "history.csv")) == 2  # both epochs trained again
    for a, b in zip(first.state_dict().values(), again.state_dict().values(), strict=True):
        assert torch.equal(a, b)  # the same seed: the same weights, now from a real run
    # the library path too: no inputs
    stale.unlink()
    (out / "model.pt").unlink()
    _, summary = run(conf, store, out, **keep)
    assert summary["resumed_from"] is None and stale.is_file()
    # a checkpoint mid-run, written by other training code: moved aside, afresh
    stale.unlink()
    (out / "model.pt").unlink()
    longer = {**conf, "iterations": 12}
    monkeypatch.setattr(checkpoint, "training_code", lambda: "other code")
    _, summary = run(longer, store, out, **keep)
    assert summary["resumed_from"] is None and stale.is_file()


def test_a_finished_run_removes_its_checkpoint_and_a_longer_run_trains_afresh(store, tmp_path):
    """The checkpoint is crash recovery only: once model.pt is written it is removed, so a
    finished folder holds one copy of the weights, not three. A finished run extended to more
    iterations then trains from its initial weights (never from stale ones), to the weights of
    a longer run from the start."""
    out, conf = tmp_path / "out", {"iterations": 8, "checkpoint_every": 4, "val_every": 4}
    run(conf, store, out, inputs={"files": "a"})
    assert not (out / "checkpoint.pt").exists() and not (out / "best.pt").exists()
    assert (out / "model.pt").is_file()
    assert not list(out.glob("*.stale")) and not list(out.glob(".*"))  # nothing moved aside
    longer = {**conf, "iterations": 16}
    extended, summary = run(longer, store, out, inputs={"files": "a"})
    assert summary["resumed_from"] is None and summary["iterations"] == 16
    assert [r["iteration"] for r in T.read_history(out / "history.csv")] == [4, 8, 12, 16]
    straight, _ = run(longer, store, tmp_path / "straight")
    for a, b in zip(extended.state_dict().values(), straight.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    assert not (out / "checkpoint.pt").exists()


def test_the_checkpoint_stays_until_model_pt_is_written(store, tmp_path, monkeypatch):
    """A run that fails (or is killed) before model.pt is written keeps its checkpoint; a
    finished run called again removes what a kill between model.pt and the removal left."""
    from vprscale.deep.train import checkpoint
    from vprscale.deep.train.outputs import RankLog

    out, conf = tmp_path / "out", {"iterations": 8, "checkpoint_every": 4, "val_every": 4}

    def fail(*args, **kwargs):
        raise OSError("disk full")

    with monkeypatch.context() as patch:
        patch.setattr(T, "save_trained", fail)
        with pytest.raises(OSError, match="disk full"):
            run(conf, store, out)
    assert (out / "checkpoint.pt").is_file() and not (out / "model.pt").exists()
    assert torch.load(out / "checkpoint.pt", weights_only=True)["iteration"] == 8
    with pytest.raises(RuntimeError, match="model.pt is not written"):
        checkpoint.remove_scratch(out, RankLog(True))
    assert (out / "checkpoint.pt").is_file()
    # a run killed after writing model.pt, before removing the checkpoint and best.pt
    (out / "checkpoint.pt").unlink()
    _, summary = run(conf, store, out)
    (out / "checkpoint.pt").write_bytes(b"left by a kill")
    (out / "best.pt").write_bytes(b"left by a kill")
    _, again = run(conf, store, out)
    assert again["seconds"] == summary["seconds"]  # finished: not trained again
    assert not (out / "checkpoint.pt").exists() and not (out / "best.pt").exists()
    # keep_checkpoint: kept after training and on a finished run's second call
    kept = tmp_path / "kept"
    run(conf, store, kept, keep_checkpoint=True)
    run(conf, store, kept, keep_checkpoint=True)
    assert (kept / "checkpoint.pt").is_file()


def test_an_unreadable_checkpoint_is_moved_aside_and_training_starts_afresh(store, tmp_path):
    """Issue 13.7: a truncated checkpoint.pt (neither an input nor an output) blocked training
    with a torch error naming no file. Now it is moved aside, never deleted, with a warning."""
    out, conf = tmp_path / "out", {"iterations": 8, "checkpoint_every": 4, "val_every": 4}
    first, _ = run(conf, store, out, keep_checkpoint=True)
    (out / "model.pt").unlink()
    good = (out / "checkpoint.pt").read_bytes()
    (out / "checkpoint.pt").write_bytes(good[: len(good) // 3])
    for inputs in (None, {"files": "a"}):  # the library path and the pipeline's
        again, summary = run({**conf, "iterations": 12}, store, out, inputs=inputs)
        aside = out / "checkpoint.pt.unreadable"
        assert summary["resumed_from"] is None and aside.read_bytes() == good[: len(good) // 3]
        aside.unlink()
        (out / "model.pt").unlink()
        (out / "checkpoint.pt").write_bytes(good[: len(good) // 3])
    # a damaged model file names itself and says how to rebuild it
    (out / "model.pt").write_bytes(b"not a torch file")
    with pytest.raises(
        OSError, match=r"model\.pt: cannot read this model file \(.*\); .* --force "
    ):
        read_model_file(out / "model.pt")


# ---- subprocess runs: kill and resume, DDP


def main(argv=None) -> None:
    """Entry point of the subprocess runs: ``python tests/test_train.py STORE OUT [...]``."""
    p = argparse.ArgumentParser()
    p.add_argument("store")
    p.add_argument("out")
    p.add_argument("--conf", default="{}", help="JSON train conf over FAST")
    p.add_argument("--workers", type=int, default=0)
    p.add_argument("--dropout", type=float, default=0.0)
    p.add_argument("--slow", action="store_true", help="sleep 10 ms per training sample")
    p.add_argument("--audit", help="record writes under OUT of ranks other than 0 into this dir")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    rank = int(os.environ.get("RANK", "0"))
    writes: list = []
    if args.audit and rank != 0:
        out = str(Path(args.out).resolve())

        def hook(event, hook_args):
            if event == "open" and hook_args and isinstance(hook_args[0], str | Path):
                path, mode, flags = hook_args
                writing = any(c in (mode or "") for c in "wax+") or (
                    mode is None and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT)
                )
                if writing and os.path.abspath(path).startswith(out):
                    writes.append([event, str(path)])
            elif event in ("os.rename", "os.remove", "os.mkdir") and str(hook_args[0]).startswith(
                out
            ):
                writes.append([event, str(hook_args[0])])

        sys.addaudithook(hook)
    from vprscale.log import setup_logging

    setup_logging()
    conf = T.merge_conf({**FAST, **json.loads(args.conf)})
    T.seed_everything(conf["seed"])
    model = TinyNet(dropout=args.dropout)
    tf = slow_train_tf if args.slow else train_tf
    T.train(conf, model, args.store, args.out, tf, val_tf, num_workers=args.workers)
    if args.audit and rank != 0:
        Path(args.audit, f"rank{rank}.json").write_text(json.dumps(writes))


def _python(*args, **kwargs) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, *map(str, args)], env=env, start_new_session=True, **kwargs
    )


def _finish(proc: subprocess.Popen, timeout: float = 60) -> None:
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        pytest.fail(f"{proc.args} timed out")
    assert proc.returncode == 0, proc.args


KILL_CONF = json.dumps({"iterations": 36, "val_every": 12, "checkpoint_every": 5})


def test_killed_run_resumes_to_the_uninterrupted_result(store, tmp_path):
    straight, broken = tmp_path / "straight", tmp_path / "broken"
    common = ("--conf", KILL_CONF, "--dropout", "0.3")
    uninterrupted = _python(THIS, store, straight, *common, stderr=subprocess.DEVNULL)
    victim = _python(THIS, store, broken, *common, "--slow", "--workers", "2")
    deadline = time.monotonic() + 60
    while not (broken / "checkpoint.pt").exists():
        assert victim.poll() is None, "the run ended before its first checkpoint"
        assert time.monotonic() < deadline, "no checkpoint within 60 s"
        time.sleep(0.005)
    os.killpg(victim.pid, signal.SIGKILL)  # the run and its data-loader workers
    victim.wait()
    assert victim.returncode == -signal.SIGKILL
    assert not (broken / "model.pt").exists()
    stopped_at = torch.load(broken / "checkpoint.pt", weights_only=True)["iteration"]
    assert 0 < stopped_at < 36
    _finish(_python(THIS, store, broken, *common, "--workers", "2", stderr=subprocess.DEVNULL))
    _finish(uninterrupted)
    resumed, resumed_meta = read_model_file(broken / "model.pt")
    assert resumed_meta["summary"]["resumed_from"] == stopped_at
    assert not (broken / "checkpoint.pt").exists()  # the resumed run finished: removed
    a, b = weights(straight / "model.pt"), resumed
    for name in a:
        assert torch.equal(a[name], b[name]), name  # bit-identical on CPU, same threads
    rows_a = T.read_history(straight / "history.csv")
    rows_b = T.read_history(broken / "history.csv")
    assert [r["iteration"] for r in rows_b] == [12, 24, 36]
    for ra, rb in zip(rows_a, rows_b, strict=True):
        for col in ("iteration", "epoch", "lr", "train_top1", "val_loss", "val_top1"):
            assert ra[col] == rb[col], col
        assert ra["train_loss"] == pytest.approx(rb["train_loss"], rel=1e-12)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_ddp_world_size_2_equals_single_process(store, tmp_path):
    single, ddp, audit = tmp_path / "single", tmp_path / "ddp", tmp_path / "audit"
    audit.mkdir()
    # global batch 7: rank 0 takes 4 samples per step, rank 1 takes 3
    conf = {"iterations": 20, "val_every": 10, "checkpoint_every": 7, "batch_size": 7}
    conf = ("--conf", json.dumps(conf))
    one = _python(THIS, store, single, *conf, stderr=subprocess.DEVNULL)
    torchrun = [
        "-m", "torch.distributed.run", "--nproc_per_node", "2",
        "--master_addr", "127.0.0.1", "--master_port", _free_port(),
    ]  # fmt: skip
    two = _python(*torchrun, THIS, store, ddp, *conf, "--audit", audit, stderr=subprocess.PIPE)
    _finish(two, timeout=90)
    _finish(one)
    assert json.loads((audit / "rank1.json").read_text()) == []  # rank 1 wrote nothing
    assert sorted(p.name for p in ddp.iterdir()) == sorted(  # rank 0 removed the checkpoint
        ["config.yaml", "curves.png", "history.csv", "model.pt", "places.csv"]
    )
    final, final_meta = read_model_file(ddp / "model.pt")
    assert final_meta["summary"]["world_size"] == 2
    assert yaml.safe_load((ddp / "config.yaml").read_text())["world_size"] == 2
    a, b = weights(single / "model.pt"), final
    # Same global batches and, with each rank's loss weighted by its share, the same gradient up
    # to the order of float sums (DDP all-reduces the gradients of 4 + 3 samples, one process
    # sums 7 at once): not bit-identical, ~4e-7 apart after 20 steps.
    for name in a:
        assert torch.allclose(a[name], b[name], rtol=0, atol=1e-5), name
    rows_a, rows_b = T.read_history(single / "history.csv"), T.read_history(ddp / "history.csv")
    for ra, rb in zip(rows_a, rows_b, strict=True):
        assert ra["val_top1"] == rb["val_top1"]
        assert ra["val_loss"] == pytest.approx(rb["val_loss"], abs=1e-5)


if __name__ == "__main__":
    main()
