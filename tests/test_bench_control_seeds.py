"""bench/bench_control_seeds.py's helpers: configs merged as Snakemake merges them, and a model's
random-init control of a given seed (no weights from elsewhere, the seed's own init)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import torch

_PATH = Path(__file__).resolve().parents[1] / "bench" / "bench_control_seeds.py"
_spec = importlib.util.spec_from_file_location("bench_control_seeds", _PATH)
bcs = importlib.util.module_from_spec(_spec)
sys.modules["bench_control_seeds"] = bcs
_spec.loader.exec_module(bcs)


def test_configs_merge_nested_later_wins(tmp_path):
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text("train: {lr: 0.01, iterations: 10}\nmodels: {x: {network: amosnet}}\n")
    b.write_text("train: {lr: 0.1}\nmodels: {y: {network: caffenet}}\n")
    assert bcs.merged_config([a, b]) == {
        "train": {"lr": 0.1, "iterations": 10},
        "models": {"x": {"network": "amosnet"}, "y": {"network": "caffenet"}},
    }


def test_control_conf_is_the_seeds_random_init():
    from vprscale.deep.models import initial_model, model_conf

    config = {
        "models": {
            "base": {"network": "amosnet", "input_size": 67, "init": "kaiming"},
            "hy": {
                "network": "amosnet",
                "input_size": 67,
                "init": "kaiming",
                "init_from": "base",
                "init_layers": ["conv1"],
                "seed": 1,
            },
        }
    }
    conf = bcs.control_conf(model_conf(config, "hy"), 3)
    assert conf["seed"] == 3 and conf["init_from"] is None and conf["init_layers"] == []
    assert conf["weights"] == "random-init" and conf["input_size"] == 67
    a, b = initial_model(conf, 4), initial_model(bcs.control_conf(model_conf(config, "base"), 3), 4)
    for (name, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
        assert torch.equal(x, y), name  # the same seed's init, whatever the model it stands for
    c = initial_model(bcs.control_conf(model_conf(config, "base"), 4), 4)
    assert not torch.equal(a.conv1.weight, c.conv1.weight)
