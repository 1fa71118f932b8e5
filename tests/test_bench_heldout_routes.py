"""bench/bench_heldout_routes.py end to end on a tiny held-out set: rendered once and cached,
re-rendered when its conf changes, every model scored at every layer, the CSV's route mean the
mean of its four route AUCs, and a missing model named."""

from __future__ import annotations

import csv
import importlib.util
import sys
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parents[1] / "bench" / "bench_heldout_routes.py"
_spec = importlib.util.spec_from_file_location("bench_heldout_routes", _PATH)
bhr = importlib.util.module_from_spec(_spec)
sys.modules["bench_heldout_routes"] = bhr
_spec.loader.exec_module(bhr)


def _model_file(path: Path, seed: int, norm: str) -> Path:
    from vprscale.deep.models import init_model, model_conf

    conf = {"network": "amosnet", "input_size": 67, "num_classes": 4, "init": "kaiming"}
    config = {"models": {"m": {**conf, "seed": seed, "input_norm": norm}}}
    init_model(model_conf(config, "m"), {}, path)
    return path


def test_heldout_routes_bench_scores_every_model_and_caches_the_set(tmp_path, capsys):
    a = _model_file(tmp_path / "a.pt", 0, "lcn")
    b = _model_file(tmp_path / "b.pt", 1, "lcn_colour")
    cache, out = tmp_path / "set", tmp_path / "rows.csv"
    small = ["--routes", "1", "--frames", "10", "--places", "3", "--threads", "1"]
    args = [str(a), str(b), *small, "--layers", "conv4", "conv5", "--cache", str(cache)]
    assert bhr.main([*args, "--csv", str(out)]) == 0
    assert "rendered the held-out set" in capsys.readouterr().out
    rows = list(csv.DictReader(open(out)))
    assert [(r["model"], r["layer"]) for r in rows] == [
        (str(m), layer) for m in (a, b) for layer in ("conv4", "conv5")
    ]
    assert {r["input_norm"] for r in rows} == {"lcn", "lcn_colour"}
    for r in rows:
        route = [float(r[f"route_{c}_auc"]) for c in bhr.ROUTE_CONDITIONS]
        assert float(r["route_mean_auc"]) == pytest.approx(sum(route) / 4)
        assert all(0.0 <= float(r[f"{c}_r1"]) <= 1.0 for c in ("night", "route_winter"))
    # the same set again: cached, and the same numbers for the same file
    assert bhr.main([*args[:1], *args[2:], "--csv", str(out)]) == 0
    assert "rendered" not in capsys.readouterr().out
    again = list(csv.DictReader(open(out)))
    assert again == rows[:2]
    # another set under the same cache folder: rendered anew, with its frames
    more = [str(a), "--routes", "2", "--frames", "10", "--places", "3", "--cache", str(cache)]
    assert bhr.main([*more, "--layers", "conv5", "--threads", "1"]) == 0
    assert "rendered the held-out set" in capsys.readouterr().out
    assert '"holdout_routes": 2' in (cache / "conf.json").read_text()
    assert not (tmp_path / "set.partial").exists()


def test_heldout_routes_bench_names_a_missing_model(tmp_path):
    with pytest.raises(SystemExit, match="amosnet: neither a .pt file nor a model of the run"):
        bhr.main(["amosnet", "--run", str(tmp_path)])
    with pytest.raises(SystemExit, match="model file not found"):
        bhr.main([str(tmp_path / "x.pt")])
    with pytest.raises(SystemExit, match="holdout_route_frames must be 0 or lie in"):
        bhr.main(
            [
                str(_model_file(tmp_path / "a.pt", 0, "lcn")),
                "--frames",
                "5",
                "--cache",
                str(tmp_path / "c"),
            ]
        )
