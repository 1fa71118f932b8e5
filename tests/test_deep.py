"""The deep branch end to end on a tiny config: curate -> train -> extract -> cnn rows."""

import csv
import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from test_workflow import read_table, snakemake, write_config

from vprscale.deep.store import read_store, subset_cameras
from vprscale.synthetic.routes import MAX_SEED
from vprscale.synthetic.webcams import WORLD_SEED_OFFSET, camera_world_seeds

REPO_CONFIG = "config/config.yaml"
CONV6 = ["conv3", "conv4", "conv5", "conv6", "fc7", "fc8"]
FC6 = ["conv3", "conv4", "conv5", "fc6", "fc7", "fc8"]

TINY_DEEP = {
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
                "n_cameras": 3,
                "images_per_camera": 10,
                "image_size": [64, 48],
                "holdout_cameras": 3,
            },
        }
    },
    "fractals": {
        "frac": {
            "generate": {
                "seed": 0,
                "n_classes": 3,
                "images_per_class": 6,
                "val_per_class": 2,
                "size": 64,
                "n_points": 4000,
            }
        }
    },
    "curate": {"size": 64, "min_images": 5},
    "train": {"iterations": 4, "batch_size": 6, "val_every": 2, "checkpoint_every": 2},
    "models": {
        "frac_caffenet": {"network": "caffenet", "input_size": 67, "train_on": "frac"},
        "hybridnet": {
            "network": "hybridnet",
            "input_size": 67,
            "init_from": "frac_caffenet",
            "init_layers": ["conv1", "conv2", "conv3", "conv4", "conv5"],
            "train_on": "cams",
        },
        "amosnet_random": {"network": "amosnet", "input_size": 67, "seed": 1},
    },
    "cnn": {"batch_size": 4},
    "methods": ["sad", "cnn"],
    # the scaling study rides on the same run (tests/test_scaling.py checks its outputs)
    "scaling": {
        "model": "hybridnet",
        "cameras": [2],
        "train": {"iterations": 2},
        "rows": [{"layer": "conv5", "encoder": "none"}],
    },
}


@pytest.fixture(scope="module")
def deep_run(tmp_path_factory):
    work = tmp_path_factory.mktemp("deep")
    write_config(work, TINY_DEEP)
    snakemake(work)
    return work


def test_cnn_rows_for_every_model_and_layer_with_their_weights(deep_run):
    rows = [r for r in read_table(deep_run / "results/tables/auc.csv") if r["method"] == "cnn"]
    rows = [r for r in rows if "trained:cams_c" not in r["weights"]]  # the scaling study
    got = {(r["network"], r["layer"], r["weights"]) for r in rows}
    assert got == {
        *(("caffenet", layer, "fractal-pretrain") for layer in FC6),
        *(("hybridnet", layer, "fractal-pretrain+trained:cams") for layer in CONV6),
        *(("amosnet", layer, "random-init") for layer in CONV6),
    }
    for r in rows:
        assert r["encoder"] == "none" and r["n_queries"] == "10"
        assert 0.0 <= float(r["auc"]) <= float(r["recall_at_1"]) + 1e-9


# ---- the scaling study and the held-out places (TINY_DEEP's scaling: section)


def test_the_study_trains_each_subset_and_tables_it(deep_run):
    with open(deep_run / "results/tables/scaling.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["model"] for r in rows] == ["hybridnet_c2", "hybridnet_call"]
    full = read_store(deep_run / "results/curated/cams")
    assert [int(r["cameras"]) for r in rows] == [2, full.n_classes]
    assert all(r["iterations"] == "2" for r in rows)
    key = "tiny:night@conv5/none"
    for r in rows:
        for c in ("dusk", "night", "winter", "fog"):
            assert 0.0 <= float(r[f"heldout_{c}_r1"]) <= 1.0
            assert 0.0 <= float(r[f"init_{c}_r1"]) <= 1.0
        assert 0.0 <= float(r[f"{key}_low"]) <= float(r[key]) <= float(r[f"{key}_high"]) <= 1.0
    assert "held-out night R@1 / AUC (init)" in (deep_run / "results/tables/scaling.md").read_text()
    assert (deep_run / "results/figures/scaling.png").stat().st_size > 1000
    # nested subsets of the curated archive's cameras; "all" is every camera
    two, every = (read_store(deep_run / f"results/curated/cams_c{k}") for k in ("2", "all"))
    assert set(two.cameras) < set(every.cameras) == set(full.cameras)
    assert two.cameras == subset_cameras(full, 2)
    assert set(subset_cameras(full, 1)) <= set(subset_cameras(full, 2))  # nested
    # the study's rows only (conv5, encoder none), each with its own weights label
    auc = read_table(deep_run / "results/tables/auc.csv")
    study = [r for r in auc if "trained:cams_c" in r["weights"]]
    assert {(r["layer"], r["encoder"]) for r in study} == {("conv5", "none")}
    assert {r["weights"] for r in study} == {
        f"fractal-pretrain+trained:cams_c{k}" for k in ("2", "all")
    }


def test_training_records_the_held_out_places(deep_run):
    history = read_table(deep_run / "results/models/hybridnet/history.csv")
    assert "place_night_r1" in history[0] and len(history) == 2
    places = read_table(deep_run / "results/models/hybridnet/places.csv")
    assert {r["iteration"] for r in places} == {"0", "2", "4"}
    assert {r["condition"] for r in places} == {"dusk", "night", "winter", "fog"}
    # a model trained on fractals has no held-out places: places.csv is the header alone
    assert read_table(deep_run / "results/models/frac_caffenet/places.csv") == []


def test_feature_cache_layout(deep_run):
    path = deep_run / "results/features/tiny/night/hybridnet.h5"
    with h5py.File(path) as h5:
        assert sorted(h5) == sorted(CONV6)
        assert h5["conv5"].shape == (10, 256, 3, 3) and h5["fc7"].shape == (10, 4096)
        assert h5.attrs["weights"] == "fractal-pretrain+trained:cams"
        assert json.loads(h5.attrs["layers"]) == CONV6
        assert len(json.loads(h5.attrs["images"])) == 10
        assert (np.asarray(h5["conv5"]) >= 0).all()  # post-ReLU
        for layer in CONV6:  # lossless compression in chunks of whole frames
            assert "32015" in h5[layer]._filters  # Zstandard
            assert h5[layer].chunks[1:] == h5[layer].shape[1:]


def test_hybridnet_starts_from_the_fractal_caffenet(deep_run):
    import torch

    from vprscale.deep.models import initial_model, model_conf

    config = yaml.safe_load((deep_run / "config.yaml").read_text())
    config["fractals"] = config.get("fractals", {})
    init = deep_run / "results/models/frac_caffenet/model.pt"
    model = initial_model(model_conf(config, "hybridnet"), 3, init_file=init)
    source = torch.load(init, weights_only=True)["state_dict"]
    assert torch.equal(model.conv3.weight, source["conv3.weight"])
    history = read_table(deep_run / "results/models/hybridnet/history.csv")
    assert [int(r["iteration"]) for r in history] == [2, 4]


def test_curation_report_and_training_outputs(deep_run):
    curated = deep_run / "results/curated/cams"
    for name in ("manifest.csv", "removed.csv", "counts.csv", "summary.md", "store.json"):
        assert (curated / name).is_file(), name
    for model in ("frac_caffenet", "hybridnet"):
        for name in ("model.pt", "history.csv", "curves.png", "config.yaml"):
            assert (deep_run / "results/models" / model / name).is_file(), (model, name)
        for name in ("checkpoint.pt", "best.pt"):  # removed once model.pt is written
            assert not (deep_run / "results/models" / model / name).exists(), (model, name)


def test_a_second_run_of_a_config_with_scaling_has_nothing_to_do(deep_run):
    """The scaling table (results/tables/scaling.csv, which reads auc.csv) is not merged into
    auc.csv: it was, so every later run of such a config reran the merge, which then failed."""
    assert (deep_run / "results/tables/scaling.csv").is_file()
    dry = snakemake(deep_run, "-n")
    assert "Nothing to be done" in dry.stdout + dry.stderr, dry.stdout + dry.stderr


def test_a_changed_training_setting_reruns_training_and_what_follows_only(deep_run):
    config = yaml.safe_load((deep_run / "config.yaml").read_text())
    config["models"]["hybridnet"]["train"] = {"iterations": 6}
    write_config(deep_run, config)
    out = snakemake(deep_run, "-n", "--quiet", "rules")
    text = out.stdout + out.stderr
    assert "train_model" in text and "extract_features" in text
    for rule in ("curate", "generate_fractals", "init_model", "seqslam_preprocess"):
        assert rule not in text, rule
    write_config(deep_run, TINY_DEEP)


def test_training_and_test_places_never_coincide():
    """The webcam archive's worlds are other places than the route benchmark's (as SPED)."""
    config = yaml.safe_load(open(REPO_CONFIG))
    route_seeds = {d["generate"]["seed"] for d in config["datasets"].values()}
    for archive in config["webcams"].values():
        seeds = camera_world_seeds(archive["generate"])
        assert len(set(seeds)) == len(seeds)
        assert min(seeds) >= WORLD_SEED_OFFSET > MAX_SEED >= max(route_seeds)
        assert not set(seeds) & route_seeds


def test_an_edited_webcam_image_retrains_across_separate_invocations(tmp_path):
    """Issue 13.1 end to end: train, replace one image of a root: archive, `curate_all`, then
    `train_all` in another invocation must retrain (it said "Nothing to be done"); and 13.3: a
    forced retrain trains afresh (it resumed the final checkpoint and trained nothing)."""
    from vprscale.synthetic.webcams import generate_webcam_archive

    archive = tmp_path / "archive"
    generate_webcam_archive(TINY_DEEP["webcams"]["cams"]["generate"], archive)
    config = {
        **{k: TINY_DEEP[k] for k in ("datasets", "curate", "train", "cnn")},
        "webcams": {"cams": {"kind": "amos", "root": str(archive)}},
        "fractals": {},
        "models": {"amosnet": {"network": "amosnet", "input_size": 67, "train_on": "cams"}},
        "methods": ["sad"],
        "encoders": {},
        "sequence": {},
    }
    work = tmp_path / "work"
    write_config(work, config)
    snakemake(work, "--cores", "2", "train_all")
    # the checkpoint is removed once model.pt is written; not an output, so nothing reruns
    models = work / "results/models/amosnet"
    assert (models / "model.pt").is_file() and not (models / "checkpoint.pt").exists()
    dry = snakemake(work, "-n", "--cores", "2", "train_all")
    assert "Nothing to be done" in dry.stdout + dry.stderr
    # issue 13.3 end to end: a forced retrain trains from the start, not from the final checkpoint
    snakemake(work, "--cores", "2", "train_all", "--forcerun", "train_model")
    log = (work / "results/logs/train_model/amosnet.log").read_text()
    assert "resuming" not in log and "removed checkpoint.pt" in log, log
    assert not list(models.glob("checkpoint.pt*"))  # none left, none moved aside
    # issue 13.1: an edited image, curated in one invocation, retrains in the next
    kept = [r for r in read_table(work / "results/curated/cams/manifest.csv")]
    a = next(r for r in kept if r["split"] == "train")
    b = next(r for r in kept if r["camera"] != a["camera"])
    src = [
        Path(r["source"]) if Path(r["source"]).is_absolute() else archive / r["source"]
        for r in (a, b)
    ]
    src[0].write_bytes(src[1].read_bytes())
    snakemake(work, "--cores", "2", "curate_all")
    dry = snakemake(work, "-n", "--quiet", "rules", "--cores", "2", "train_all")
    assert "train_model" in dry.stdout + dry.stderr, dry.stdout


def test_a_caffemodel_of_other_layer_names_fails_in_the_workflow(tmp_path):
    """Issue 13.2 end to end: the job exited 0 with random weights labelled caffe:<file>."""
    import numpy as np
    from test_caffemodel import layer, net

    weights = tmp_path / "mine.caffemodel"
    blobs = [np.zeros((4, 3, 3, 3), np.float32), np.zeros(4, np.float32)]
    weights.write_bytes(net(layer("my_conv1", "Convolution", blobs)))
    config = {
        "datasets": TINY_DEEP["datasets"],
        "webcams": {},
        "fractals": {},
        "models": {"caf": {"network": "caffenet", "input_size": 67, "caffemodel": str(weights)}},
        "methods": ["sad"],
        "encoders": {},
        "sequence": {},
    }
    work = tmp_path / "work"
    write_config(work, config)
    proc = snakemake(work, "--cores", "2", "train_all", check=False)
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0
    assert "models.caf.caffemodel:" in out and "has no weights for conv1, conv2" in out, out
    assert "my_conv1" in out
    assert not (work / "results/models/caf/model.pt").exists()
