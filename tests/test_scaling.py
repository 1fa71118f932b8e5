"""The scaling study and the held-out places in the workflow, end to end on a tiny config."""

from __future__ import annotations

import copy
import csv

import pytest
from test_workflow import read_table, snakemake, write_config

from vprscale.config import ConfigError
from vprscale.deep.store import read_store, subset_cameras
from vprscale.plan import resolve

TINY_SCALE = {
    "datasets": {
        "tiny": {
            "kind": "synthetic_route",
            "generate": {
                "seed": 3,
                "n_frames": 10,
                "image_size": [64, 48],
                "traverses": {"day": {"condition": "day"}, "night": {"condition": "night"}},
            },
        }
    },
    "webcams": {
        "cams": {
            "kind": "synthetic_webcams",
            "generate": {
                "seed": 5,
                "n_cameras": 6,
                "images_per_camera": 6,
                "image_size": [64, 48],
                "holdout_cameras": 4,
                "black_fraction": 0.0,
                "corrupt_fraction": 0.0,
            },
        }
    },
    "curate": {"size": 76, "min_images": 4},
    "train": {"iterations": 4, "batch_size": 6, "val_every": 2, "checkpoint_every": 2},
    "models": {
        "amosnet": {
            "network": "amosnet",
            "input_size": 67,
            "init": "kaiming",
            "input_norm": "lcn",
            "train_on": "cams",
        },
    },
    "cnn": {"batch_size": 4, "layers": ["conv5"]},
    "encoders": {"multiscale": {}},
    "methods": ["cnn"],
    "evaluation": {"bootstrap": 100},
    "scaling": {"model": "amosnet", "cameras": [2], "train": {"iterations": 2}},
}


@pytest.fixture(scope="module")
def scale_run(tmp_path_factory):
    work = tmp_path_factory.mktemp("scale")
    write_config(work, TINY_SCALE)
    snakemake(work)
    return work


def test_the_study_trains_each_subset_and_tables_it(scale_run):
    with open(scale_run / "results/tables/scaling.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["model"] for r in rows] == ["amosnet_c2", "amosnet_call"]
    assert [int(r["cameras"]) for r in rows] == [2, 6]
    assert all(r["iterations"] == "2" for r in rows)
    key = "tiny:night@conv5/multiscale"
    for r in rows:
        for c in ("dusk", "night", "winter", "fog"):
            assert 0.0 <= float(r[f"heldout_{c}_r1"]) <= 1.0
            assert 0.0 <= float(r[f"init_{c}_r1"]) <= 1.0
        assert 0.0 <= float(r[f"{key}_low"]) <= float(r[key]) <= float(r[f"{key}_high"]) <= 1.0
    assert (
        "held-out night R@1 / AUC (init)" in (scale_run / "results/tables/scaling.md").read_text()
    )
    assert (scale_run / "results/figures/scaling.png").stat().st_size > 1000
    # nested subsets of the curated archive's cameras
    full = read_store(scale_run / "results/curated/cams")
    two, every = (read_store(scale_run / f"results/curated/cams_c{k}") for k in ("2", "all"))
    assert set(two.cameras) < set(every.cameras) == set(full.cameras)
    assert two.cameras == subset_cameras(full, 2)
    assert set(subset_cameras(full, 2)) <= set(subset_cameras(full, 4))  # nested
    # the study's rows only: conv5 multiscale, and never a holistic or 'none' row of its models
    auc = read_table(scale_run / "results/tables/auc.csv")
    study = [r for r in auc if r["weights"].startswith("trained:cams_c")]
    assert {(r["layer"], r["encoder"]) for r in study} == {("conv5", "multiscale")}
    assert {r["weights"] for r in study} == {f"trained:cams_c{k}" for k in ("2", "all")}


def test_training_records_the_held_out_places(scale_run):
    history = read_table(scale_run / "results/models/amosnet/history.csv")
    assert "place_night_r1" in history[0] and len(history) == 2
    places = read_table(scale_run / "results/models/amosnet/places.csv")
    assert {r["iteration"] for r in places} == {"0", "2", "4"}
    assert {r["condition"] for r in places} == {"dusk", "night", "winter", "fog"}


def test_scaling_config_errors_name_the_key():
    config = copy.deepcopy(TINY_SCALE)
    config["scaling"]["model"] = "nonet"
    with pytest.raises(ConfigError, match=r"scaling.model: unknown model 'nonet'"):
        resolve(config)
    config = copy.deepcopy(TINY_SCALE)
    config["models"]["amosnet"]["train_on"] = None
    with pytest.raises(ConfigError, match=r"scaling.model: 'amosnet' is not trained on a webcam"):
        resolve(config)
    config = copy.deepcopy(TINY_SCALE)
    config["scaling"]["rows"] = [{"layer": "conv5", "encoder": "holistic"}]
    with pytest.raises(ConfigError, match=r"scaling.rows: \(conv5, holistic\) is not a cnn row"):
        resolve(config)
    config = copy.deepcopy(TINY_SCALE)
    config["scaling"]["cameras"] = [2, 2]
    with pytest.raises(ConfigError, match=r"scaling.cameras: repeated counts"):
        resolve(config)
