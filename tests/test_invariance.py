"""Issue 14's instruments: held-out places (generator, place validation during training), the
input front ends, photometric augmentation, and the authors' mean image."""

from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from vprscale.deep import train as T
from vprscale.deep.curate import curate_archive, resolve_curate_conf
from vprscale.deep.nets import NETWORKS, build_network
from vprscale.deep.nets.preprocess import (
    CaffeTransform,
    Photometric,
    normalise_input,
    preprocess,
    preprocess_batch,
    val_transform,
)
from vprscale.deep.store import read_store
from vprscale.deep.train.checkpoint import read_model_file
from vprscale.deep.train.places import PlaceValidation, place_scores, read_places
from vprscale.synthetic.webcams import (
    HOLDOUT_CONDITIONS,
    HOLDOUT_DIR,
    WORLD_SEED_OFFSET,
    camera_world_seeds,
    generate_webcam_archive,
    holdout_world_seeds,
)

SHARED_MEAN = Path(__file__).resolve().parents[2] / "shared/data/weights/amosnet_mean.npy"
ARCHIVE = {"n_cameras": 5, "images_per_camera": 6, "holdout_cameras": 4, "image_size": [64, 48]}


def _tree(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("archive")
    generate_webcam_archive(ARCHIVE, root, workers=2)
    return root


# ---- the generator: held-out places, workers


def test_archive_is_the_same_for_any_number_of_workers(archive, tmp_path):
    generate_webcam_archive(ARCHIVE, tmp_path, workers=1)
    assert _tree(tmp_path) == _tree(archive)


def test_holdout_places_are_other_cameras_in_every_condition(archive):
    manifest = json.loads((archive / "manifest.json").read_text())
    holdout = manifest["holdout"]
    assert len(holdout) == 4 and not set(holdout) & set(manifest["cameras"])
    for camera, entries in holdout.items():
        assert [e["condition"] for e in entries] == list(HOLDOUT_CONDITIONS)
        for e in entries:
            assert e["file"] == f"{HOLDOUT_DIR}/{camera}/{e['condition']}.jpg"
            assert (archive / e["file"]).is_file()
    places = read_places(archive / "manifest.json")
    assert list(places) == sorted(holdout) and set(places[next(iter(places))]) == set(
        HOLDOUT_CONDITIONS
    )
    # their worlds are neither a training camera's nor a route's (route seeds are below 2**31)
    seeds = holdout_world_seeds(ARCHIVE)
    assert len(seeds) == 4 and min(seeds) >= WORLD_SEED_OFFSET
    assert not set(seeds) & set(camera_world_seeds(ARCHIVE))


def test_curation_never_makes_a_holdout_camera_a_class(archive, tmp_path):
    curate_archive(resolve_curate_conf({"min_images": 2}), archive, tmp_path / "store")
    store = read_store(tmp_path / "store")
    manifest = json.loads((archive / "manifest.json").read_text())
    assert set(store.cameras) <= set(manifest["cameras"])
    assert not any(HOLDOUT_DIR in r.image or r.camera in manifest["holdout"] for r in store.rows)


def test_a_manifest_without_holdout_places_is_refused_by_name(tmp_path):
    (tmp_path / "manifest.json").write_text(json.dumps({"cameras": {}}))
    with pytest.raises(ValueError, match=r"manifest\.json: no 'holdout' section"):
        read_places(tmp_path / "manifest.json")


# ---- place scores, by hand


def test_place_scores_by_hand():
    ref = np.eye(3)
    assert place_scores(ref, ref) == {"r1": 1.0, "auc": 1.0}
    # query 0 matches ref 1 best (wrong), queries 1 and 2 their own: R@1 2/3; the wrong match has
    # the highest score, so precision starts at 0: the area is below 2/3
    query = np.array([[0.0, 1.0, 0.0], [0.0, 0.9, 0.1], [0.0, 0.0, 0.8]])
    query /= np.linalg.norm(query, axis=1, keepdims=True)
    s = place_scores(ref, query)
    assert s["r1"] == pytest.approx(2 / 3)
    assert 0.0 < s["auc"] < 2 / 3


# ---- front ends and photometric augmentation


def test_standardise_sets_the_channel_means_and_the_grey_spread():
    rng = np.random.default_rng(0)
    image = (rng.random((40, 50, 3)) * 160 + 40).astype(np.uint8)
    out = normalise_input(image, "standardise").astype(np.float64)
    assert np.allclose(out.reshape(-1, 3).mean(axis=0), 128.0, atol=1.0)
    assert out.mean(axis=2).std() == pytest.approx(48.0, rel=0.03)
    # a darker copy of the same scene (an illumination change) standardises to the same image
    darker = (image.astype(np.float64) * 0.5).round().astype(np.uint8)
    diff = np.abs(normalise_input(darker, "standardise").astype(int) - out).mean()
    assert diff < 2.0


def test_histeq_is_grey_and_ignores_a_monotone_change_of_brightness():
    rng = np.random.default_rng(1)
    grey = rng.choice(np.arange(0, 200, 4), (30, 30)).astype(np.uint8)
    image = np.repeat(grey[:, :, None], 3, axis=2)
    out = normalise_input(image, "histeq")
    assert out.dtype == np.uint8 and (out[:, :, 0] == out[:, :, 1]).all()
    brighter = (np.sqrt(image / 255.0) * 255.0).round().astype(np.uint8)  # strictly increasing
    assert (normalise_input(brighter, "histeq") == out).all()
    assert out.max() == 255  # stretched to the full range


def test_lcn_removes_a_brightness_offset_and_a_contrast_gain():
    rng = np.random.default_rng(6)
    base = cv2.GaussianBlur(rng.random((96, 96)).astype(np.float32), (0, 0), 2) * 400
    image = np.repeat(np.clip(base - base.mean() + 90, 0, 255)[:, :, None], 3, axis=2)
    out = normalise_input(image.astype(np.uint8), "lcn")
    assert out.dtype == np.uint8 and (out[:, :, 0] == out[:, :, 2]).all()
    assert abs(float(out.mean()) - 128.0) < 8.0
    shifted = normalise_input((image + 40).astype(np.uint8), "lcn")  # brighter: an offset
    assert np.abs(shifted.astype(int) - out).mean() < 1.0
    darker = normalise_input((image * 0.5).round().astype(np.uint8), "lcn")  # a gain
    assert np.abs(darker.astype(int) - out).mean() < 3.0


def test_lcn_colour_is_lcn_as_lightness_with_the_image_colours():
    rng = np.random.default_rng(7)
    base = cv2.GaussianBlur(rng.random((96, 96)).astype(np.float32), (0, 0), 2) * 400
    grey = np.clip(base - base.mean() + 90, 0, 255).astype(np.uint8)
    image = np.repeat(grey[:, :, None], 3, axis=2)
    lcn = normalise_input(image, "lcn")
    colour = normalise_input(image, "lcn_colour")
    assert colour.shape == image.shape and colour.dtype == np.uint8
    # a grey image has no colour to keep: a grey output whose L* is lcn's grey (up to rounding)
    assert np.abs(colour[:, :, 0].astype(int) - colour[:, :, 2]).max() <= 2
    colour_l = cv2.cvtColor(colour, cv2.COLOR_RGB2LAB)[:, :, 0].astype(int)
    assert np.abs(colour_l - lcn[:, :, 0]).max() <= 2
    # a red left half and a blue right half keep their hues; lightness is lcn's, so a brighter
    # copy (an offset) gives the same lightness
    tinted = image.astype(np.int32)
    tinted[:, :48, 0] += 60
    tinted[:, 48:, 2] += 60
    tinted = np.clip(tinted, 0, 255).astype(np.uint8)
    out = normalise_input(tinted, "lcn_colour").astype(int)
    assert (out[:, :48, 0] > out[:, :48, 2]).mean() > 0.95
    assert (out[:, 48:, 2] > out[:, 48:, 0]).mean() > 0.95
    lightness = cv2.cvtColor(out.astype(np.uint8), cv2.COLOR_RGB2LAB)[:, :, 0].astype(int)
    brighter = normalise_input(
        np.clip(tinted.astype(int) + 30, 0, 255).astype(np.uint8), "lcn_colour"
    )
    brighter_l = cv2.cvtColor(brighter, cv2.COLOR_RGB2LAB)[:, :, 0].astype(int)
    assert np.abs(brighter_l - lightness).mean() < 2.0


def test_clahe_and_unknown_front_ends():
    image = np.random.default_rng(2).integers(0, 80, (32, 32, 3)).astype(np.uint8)
    out = normalise_input(image, "clahe")
    assert out.shape == image.shape and out.dtype == np.uint8 and out.std() > image.std()
    assert normalise_input(image, "none") is image
    with pytest.raises(ValueError, match="input_norm must be one of none, standardise"):
        normalise_input(image, "equalise")


def test_photometric_augmentation_is_seeded_and_off_by_default():
    image = np.random.default_rng(3).integers(0, 255, (40, 40, 3)).astype(np.uint8)
    plain = preprocess(image, 33, train=True, rng=np.random.default_rng(5), resize=40)
    off = preprocess(
        image, 33, train=True, rng=np.random.default_rng(5), resize=40, photometric=Photometric()
    )
    assert torch.equal(plain, off)  # no draws at all: the crops stay those of the default
    jitter = Photometric(0.3, 0.3, 0.1, 0.1)
    a = preprocess(
        image, 33, train=True, rng=np.random.default_rng(5), resize=40, photometric=jitter
    )
    b = preprocess(
        image, 33, train=True, rng=np.random.default_rng(5), resize=40, photometric=jitter
    )
    assert torch.equal(a, b) and not torch.equal(a, plain)
    # never at evaluation
    assert torch.equal(
        preprocess(image, 33, resize=40, photometric=jitter), preprocess(image, 33, resize=40)
    )


def test_train_conf_photometric_is_checked_by_key():
    with pytest.raises(ValueError, match="train.photometric: unknown key hue"):
        T.merge_conf({"photometric": {"hue": 0.1}})
    with pytest.raises(ValueError, match=r"train.photometric.gamma must lie in \[0, 1\)"):
        T.merge_conf({"photometric": {"gamma": 2}})
    assert T.merge_conf({"photometric": {"gamma": 0.2}})["photometric"] == {
        "gamma": 0.2,
        "contrast": 0.0,
        "brightness": 0.0,
        "colour": 0.0,
    }


def test_saturation_and_greyscale_augmentation():
    from vprscale.deep.nets.preprocess import GREY_WEIGHTS_RGB

    image = np.random.default_rng(3).integers(0, 255, (40, 40, 3)).astype(np.uint8)
    rng = np.random.default_rng
    grey = Photometric(greyscale=1.0)(image, rng(1))
    luma = image.astype(np.float32) @ np.array(GREY_WEIGHTS_RGB, np.float32)
    assert (grey[..., 0] == grey[..., 1]).all() and (grey[..., 1] == grey[..., 2]).all()
    assert np.abs(grey[..., 0].astype(np.float32) - luma).max() <= 0.5 + 1e-3
    # greyscale p: about p of the draws; saturation keeps each pixel's grey, scales its colour
    made_grey = [
        (lambda o: (o[..., 0] == o[..., 2]).all())(Photometric(greyscale=0.3)(image, rng(i)))
        for i in range(200)
    ]
    assert 0.2 < np.mean(made_grey) < 0.4
    for seed in range(5):
        out = Photometric(saturation=0.8)(image, rng(seed)).astype(np.float32)
        u = rng(seed).random()  # the one draw: saturation 1 + (2u - 1) 0.8
        factor = 1.0 + (2.0 * u - 1.0) * 0.8
        want = luma[..., None] + factor * (image - luma[..., None])
        inside = (want > 1) & (want < 254)  # away from the clip
        assert np.abs(out - want)[inside].max() <= 0.5 + 1e-3
    # the merged conf holds them only when set, and checks them
    assert "saturation" not in T.merge_conf({})["photometric"]
    assert T.merge_conf({"photometric": {"greyscale": 1}})["photometric"]["greyscale"] == 1.0
    with pytest.raises(ValueError, match=r"train.photometric.saturation must lie in \[0, 1\]"):
        T.merge_conf({"photometric": {"saturation": 1.5}})


# ---- the place validation during training


@pytest.fixture(scope="module")
def store(archive, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("curated") / "store"
    curate_archive(resolve_curate_conf({"min_images": 2, "size": 64}), archive, out)
    return out


def test_training_measures_held_out_places_from_iteration_0(archive, store, tmp_path):
    torch.set_num_threads(1)
    st = read_store(store)
    size, net = 67, "amosnet"
    tf = CaffeTransform(67, tuple(NETWORKS[net].mean), False, 76, "standardise")
    places = PlaceValidation(archive / "manifest.json", tf, ["conv5", "fc7"], size=st.size)
    assert len(places) == 4 and places.conditions == ["dusk", "night", "winter", "fog"]
    conf = T.merge_conf(
        {"iterations": 4, "batch_size": 4, "val_every": 2, "checkpoint_every": 2, "lr": 0.001}
    )
    T.seed_everything(0)
    model = build_network(net, num_classes=st.n_classes, input_size=size, init="kaiming")
    before = places(model)
    train_tf = CaffeTransform(67, tuple(NETWORKS[net].mean), True, 76, "standardise")
    T.train(conf, model, st, tmp_path / "run", train_tf, tf, places=places)
    with open(tmp_path / "run" / "places.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert sorted({int(r["iteration"]) for r in rows}) == [0, 2, 4]
    assert {r["layer"] for r in rows} == {"conv5", "fc7"} and len(rows) == 3 * 2 * 4
    first = {(r["layer"], r["condition"]): float(r["r1"]) for r in rows if r["iteration"] == "0"}
    assert first == {(lay, c): before[lay][c]["r1"] for lay in before for c in before[lay]}
    history = T.read_history(tmp_path / "run" / "history.csv")
    assert [h["iteration"] for h in history] == [2, 4]
    final = {
        c: float(r["auc"])
        for r in rows
        if r["iteration"] == "4" and r["layer"] == "conv5"
        for c in [r["condition"]]
    }
    assert history[-1]["place_night_auc"] == pytest.approx(final["night"])
    for c in places.conditions:
        assert 0.0 <= history[-1][f"place_{c}_r1"] <= 1.0


# ---- the authors' mean image


def test_read_mean_file_checks_the_shape(tmp_path):
    from vprscale.deep.models import read_mean_file

    np.save(tmp_path / "bad.npy", np.zeros((3, 227, 227)))
    with pytest.raises(ValueError, match=r"bad\.npy: a mean image must be .* got shape"):
        read_mean_file(tmp_path / "bad.npy")
    np.save(tmp_path / "ok.npy", np.full((1, 3, 256, 256), 7.0))
    assert read_mean_file(tmp_path / "ok.npy").shape == (3, 256, 256)


@pytest.mark.skipif(not SHARED_MEAN.is_file(), reason="needs ../shared/data/weights")
def test_the_authors_mean_image_is_subtracted_cropped_like_the_image(tmp_path):
    from vprscale.deep.extract import mean_for
    from vprscale.deep.models import init_model, load_model

    conf = {
        "model": "amosnet_authors",
        "network": "amosnet",
        "seed": 0,
        "input_size": 227,
        "init": "caffe",
        "num_classes": 4,
        "caffemodel": None,
        "init_from": None,
        "init_layers": [],
        "weights": "random-init",
        "mean_file": str(SHARED_MEAN),
    }
    init_model(conf, {"mean": str(SHARED_MEAN)}, tmp_path / "model.pt")
    _, meta = load_model(tmp_path / "model.pt")
    authors = np.load(SHARED_MEAN).astype(np.float32)
    mean = mean_for(meta, 256)
    assert np.array_equal(mean, authors)
    image = np.random.default_rng(0).integers(0, 255, (256, 256, 3)).astype(np.uint8)
    x = preprocess_batch([image], "amosnet", 227, mean=mean)[0].numpy()
    expected = image[14:241, 14:241, ::-1].transpose(2, 0, 1) - authors[:, 14:241, 14:241]
    assert np.allclose(x, expected, atol=1e-4)
    # without the file: the per-channel fallback
    assert mean_for({}, 256) is None
    per_channel = preprocess_batch([image], "amosnet", 227)[0].numpy()
    assert not np.allclose(per_channel, expected, atol=1.0)


def test_val_transform_keeps_the_front_end():
    t = val_transform("amosnet", 127, norm="histeq")
    image = np.random.default_rng(4).integers(0, 255, (137, 137, 3)).astype(np.uint8)
    x = t(image)
    assert torch.allclose(
        x[0], x[1] + float(NETWORKS["amosnet"].mean[1] - NETWORKS["amosnet"].mean[0])
    )


# ---- the config keys


def _config() -> dict:
    import yaml

    return yaml.safe_load((Path(__file__).resolve().parents[1] / "config/config.yaml").read_text())


def test_front_end_mean_file_and_holdout_keys_are_checked_by_name(tmp_path):
    from vprscale.config import ConfigError
    from vprscale.plan import resolve

    config = _config()
    config["models"]["amosnet"]["input_norm"] = "equalise"
    with pytest.raises(ConfigError, match=r"models.amosnet.input_norm.*'equalise' is not one of"):
        resolve(config)
    config = _config()
    config["models"]["amosnet"]["mean_file"] = str(tmp_path / "nowhere.npy")
    with pytest.raises(ConfigError, match=r"models.amosnet.mean_file: .*nowhere.npy.* not an"):
        resolve(config)
    config = _config()
    config["train"]["place_layer"] = "conv7"
    with pytest.raises(ConfigError, match=r"train.place_layer \(model amosnet\): 'conv7'"):
        resolve(config)
    config = _config()
    config["webcams"]["synthetic_amos"]["generate"]["holdout_cameras"] = -1
    with pytest.raises(ConfigError, match=r"holdout_cameras"):
        resolve(config)


def test_a_model_trained_on_an_archive_with_holdout_places_is_validated_on_them():
    from vprscale.plan import resolve

    config = _config()
    config["webcams"]["synthetic_amos"]["generate"]["holdout_cameras"] = 8
    plan = resolve(config)
    assert plan.holdout_file("synthetic_amos") == "resources/webcams/synthetic_amos/manifest.json"
    assert plan.holdout_file("fractaldb") is None
    config = _config()
    config["webcams"]["synthetic_amos"]["generate"]["holdout_cameras"] = 0
    for model in ("amosnet", "hybridnet"):  # they select on held-out places by default
        config["models"][model]["train"] = {"select": "last"}
    assert resolve(config).holdout_file("synthetic_amos") is None


class ScriptedPlaces:
    """A stand-in for PlaceValidation whose conv5 AUCs follow a script, pass by pass (the real
    one is tested above): ``night`` and ``winter`` per pass, iteration 0 first."""

    conditions = ["night", "winter"]
    layers = ["conv5"]

    def __init__(self, script):
        self.script, self.calls = list(script), 0

    def __len__(self):
        return 3

    def __call__(self, model, device="cpu"):
        night, winter = self.script[self.calls]
        self.calls += 1
        return {
            "conv5": {
                "night": {"r1": night, "auc": night},
                "winter": {"r1": winter, "auc": winter},
            }
        }


def _select_run(store, out, iterations, select, script=None, conditions=(), **kwargs):
    st = read_store(store)
    tf = CaffeTransform(67, tuple(NETWORKS["amosnet"].mean), False, 76, "standardise")
    conf = T.merge_conf(
        {
            "iterations": iterations,
            "batch_size": 4,
            "val_every": 2,
            "checkpoint_every": 2,
            "lr": 0.001,
            "select": select,
            "select_conditions": list(conditions),
        }
    )
    T.seed_everything(0)
    model = build_network("amosnet", num_classes=st.n_classes, input_size=67, init="kaiming")
    places = ScriptedPlaces(script) if script else None
    summary = T.train(conf, model, st, out, tf, tf, places=places, **kwargs)
    return summary, read_model_file(out / "model.pt")[0]


def test_select_places_keeps_the_best_held_out_pass_never_iteration_0(store, tmp_path):
    torch.set_num_threads(1)
    # mean AUC per pass: iteration 0 would win (0.9) but is the control; then 0.3, 0.7, 0.5
    script = [(0.9, 0.9), (0.2, 0.4), (0.6, 0.8), (0.5, 0.5)]
    summary, chosen = _select_run(store, tmp_path / "sel", 6, "places", script)
    assert summary["selected_iteration"] == 4
    assert summary["selected_score"] == pytest.approx(0.7)
    # best.pt held those weights while training; model.pt holds them now, so it is removed
    assert not (tmp_path / "sel" / "best.pt").exists()
    assert not (tmp_path / "sel" / "checkpoint.pt").exists()
    _, kept = _select_run(store, tmp_path / "kept", 6, "places", script, keep_checkpoint=True)
    best = torch.load(tmp_path / "kept" / "best.pt", weights_only=True)
    assert best["iteration"] == 4
    assert all(torch.equal(best["state_dict"][k], kept[k]) for k in kept)
    assert all(torch.equal(chosen[k], kept[k]) for k in kept)
    _, reference = _select_run(store, tmp_path / "four", 4, "last")  # the first 4 iterations
    _, last = _select_run(store, tmp_path / "six", 6, "last")
    assert all(torch.equal(chosen[k], reference[k]) for k in chosen)
    assert not all(torch.equal(chosen[k], last[k]) for k in chosen)
    # select_conditions [winter]: passes 2 and 4 tie at 0.5, and a tie keeps the earlier one
    tie = [(0.1, 0.1), (0.5, 0.5), (0.5, 0.5), (0.4, 0.4)]
    summary, _ = _select_run(store, tmp_path / "tie", 6, "places", tie, ["winter"])
    assert summary["selected_iteration"] == 2


def test_select_places_needs_held_out_places_and_known_conditions(store, tmp_path):
    with pytest.raises(ValueError, match="train.select is 'places' but the run has no held-out"):
        _select_run(store, tmp_path / "a", 2, "places")
    with pytest.raises(ValueError, match=r"train.select_conditions: fog not among"):
        _select_run(store, tmp_path / "b", 2, "places", [(0.1, 0.1)] * 3, ["fog"])
    with pytest.raises(ValueError, match="train.select must be one of last, places"):
        T.merge_conf({"select": "best"})


def test_selection_on_held_out_places_needs_an_archive_with_them():
    from vprscale.config import ConfigError
    from vprscale.plan import resolve

    config = _config()
    assert resolve(config).train_confs["amosnet"]["select"] == "places"  # the default run's
    config["webcams"]["synthetic_amos"]["generate"]["holdout_cameras"] = 0
    with pytest.raises(ConfigError, match=r"train.select \(model amosnet\): 'places' selects"):
        resolve(config)
    config = _config()
    config["train"]["select"] = "places"  # fractal_caffenet's fractals have no held-out places
    with pytest.raises(ConfigError, match=r"model fractal_caffenet.*'fractaldb' has none"):
        resolve(config)


def test_select_places_never_keeps_a_pass_without_a_score(store, tmp_path):
    torch.set_num_threads(1)
    nan = float("nan")
    summary, _ = _select_run(
        store, tmp_path / "n", 4, "places", [(0.1, 0.1), (nan, nan), (0.2, 0.2)]
    )
    assert summary["selected_iteration"] == 4
    with pytest.raises(RuntimeError, match="no validation pass gave a held-out score"):
        _select_run(store, tmp_path / "m", 2, "places", [(0.1, 0.1), (nan, nan)])


# ---- cameras_per_world: several places on one street


def test_cameras_per_world_puts_consecutive_cameras_in_slots_of_one_street():
    from vprscale.synthetic import webcams as W

    conf = W.resolve_webcam_conf({"n_cameras": 8, "holdout_cameras": 6, "cameras_per_world": 4})
    seeds = W.camera_world_seeds(conf)
    assert seeds[:4] == [seeds[0]] * 4 and seeds[4:] == [seeds[4]] * 4 and seeds[0] != seeds[4]
    held = W.holdout_world_seeds(conf)
    assert held[:4] == [held[0]] * 4 and held[4:] == [held[4]] * 2
    assert not set(held) & set(seeds)  # held-out streets are no training street
    for rng_of in (W._camera_rng, W._holdout_rng):
        poses = [
            W._camera_world(rng_of(conf, k), 256, W._shared(conf, k, rng_of))[1] for k in range(4)
        ]
        s = [p.s for p in poses]
        assert all(20.0 + 15.0 * j + 3.0 <= s[j] <= 20.0 + 15.0 * (j + 1) - 3.0 for j in range(4))
    # one camera a world (the default) draws and renders exactly as before the option existed
    one = W.resolve_webcam_conf({"n_cameras": 3})
    assert W.camera_world_seeds(one) == [
        W._world_draws(np.random.default_rng([0, 2014, 1 + k]))[1] for k in range(3)
    ]
    assert all(W._shared(one, k, W._camera_rng) is None for k in range(3))


def test_the_manifest_says_which_cameras_share_a_street(tmp_path):
    """cameras_per_world > 1: manifest 'worlds' maps each training camera to its street's world
    seed (train.supcon.batch_by: world reads it); one camera a world writes none."""
    from vprscale.synthetic import webcams as W

    conf = {**ARCHIVE, "n_cameras": 4, "images_per_camera": 1, "cameras_per_world": 2}
    manifest = generate_webcam_archive(conf, tmp_path / "two")
    seeds = W.camera_world_seeds(W.resolve_webcam_conf(conf))
    assert manifest["worlds"] == dict(zip(manifest["cameras"], seeds, strict=True))
    assert len(set(manifest["worlds"].values())) == 2
    one = generate_webcam_archive({**conf, "cameras_per_world": 1}, tmp_path / "one")
    assert "worlds" not in one


@pytest.mark.parametrize("value", [0, 9, 1.5])
def test_cameras_per_world_is_checked(value):
    from vprscale.synthetic.webcams import resolve_webcam_conf

    with pytest.raises(ValueError, match="cameras_per_world"):
        resolve_webcam_conf({"cameras_per_world": value})


# ---- the held-out route


def test_route_scores_count_a_best_match_within_two_frames():
    from vprscale.deep.train.places import route_scores

    ref = np.eye(8)
    best = [0, 1, 4, 3, 7, 5, 6, 0]  # query 2's best is 2 frames off, 4's 3, 7's 7
    query = np.zeros((8, 8))
    for i, j in enumerate(best):
        query[i, j] = 1.0 - 0.05 * i  # a later query is less sure
    scores = route_scores(ref, query)
    correct = [abs(j - i) <= 2 for i, j in enumerate(best)]  # 7 -> 0 is off by 7
    assert correct == [True, True, True, True, False, True, True, False]
    assert scores["r1"] == pytest.approx(6 / 8)
    # precision-recall of the best matches swept by score (correct: yes x4, no, yes x2, no):
    # precision 1 up to recall 4/8, then 4/5 at 4/8, 5/6 at 5/8, 6/7 at 6/8; the trapezoid rule
    # over those points (the tables' auc) by hand
    expected = 4 / 8 * 1.0 + (4 / 5 + 5 / 6) / 2 / 8 + (5 / 6 + 6 / 7) / 2 / 8
    assert scores["auc"] == pytest.approx(expected, abs=1e-9)


def test_holdout_route_is_rendered_apart_and_scored_in_the_place_validation(tmp_path):
    from vprscale.synthetic import webcams as W

    conf = {**ARCHIVE, "n_cameras": 2, "holdout_cameras": 2, "holdout_route_frames": 12}
    manifest = generate_webcam_archive(conf, tmp_path / "arch")
    route = manifest["holdout_route"]
    assert route["frame_spacing_m"] == 3.0
    assert list(route["traverses"]) == list(HOLDOUT_CONDITIONS)
    assert all(len(files) == 12 for files in route["traverses"].values())
    assert all(f.startswith(".holdout_route/") for f in route["traverses"]["night"])
    # its world is of the webcams' seed range, so never a route benchmark's (seeds < 2**31)
    assert W.holdout_route_seed(W.resolve_webcam_conf(conf)) >= WORLD_SEED_OFFSET
    # curation skips it: hidden folder, never a class
    store = curate_archive(
        resolve_curate_conf({"min_images": 2, "size": 64}), tmp_path / "arch", tmp_path / "st", 1
    )
    assert all(not c.startswith(".") for c in read_store(tmp_path / "st").cameras), store
    # without it (the default) nothing of it is written
    plain = generate_webcam_archive({**conf, "holdout_route_frames": 0}, tmp_path / "plain")
    assert "holdout_route" not in plain and not (tmp_path / "plain" / ".holdout_route").exists()

    torch.manual_seed(0)
    net = build_network("amosnet", num_classes=3, input_size=63, init="kaiming")
    pv = PlaceValidation(
        tmp_path / "arch" / "manifest.json", val_transform("amosnet", 63), ["conv5"], size=64
    )
    assert pv.conditions == [
        "dusk", "night", "winter", "fog", "route_dusk", "route_night", "route_winter", "route_fog"
    ]  # fmt: skip
    result = pv(net)["conv5"]
    assert set(result) == set(pv.conditions)
    assert all(0.0 <= v["r1"] <= 1.0 and 0.0 <= v["auc"] <= 1.0 for v in result.values())
    # the route's day against itself is found exactly: the scoring is the route benchmark's
    from vprscale.deep.nets import extract_features
    from vprscale.deep.train.places import _descriptor, route_scores

    d = _descriptor(extract_features(net, pv.route_tensors["day"], ["conv5"])["conv5"])
    assert route_scores(d, d) == {"r1": 1.0, "auc": 1.0}


@pytest.mark.parametrize("value", [5, 1001, -1])
def test_holdout_route_frames_is_checked(value):
    from vprscale.synthetic.webcams import resolve_webcam_conf

    with pytest.raises(ValueError, match="holdout_route_frames"):
        resolve_webcam_conf({"holdout_route_frames": value})


# ---- camera_pose and several held-out routes


def test_street_pose_draws_as_the_mounted_one_and_stands_where_a_vehicle_does():
    from vprscale.synthetic import webcams as W
    from vprscale.synthetic.world import ROUTE_CAMERA_HEIGHT_M

    mounted = W.resolve_webcam_conf({"n_cameras": 6})
    street = W.resolve_webcam_conf({"n_cameras": 6, "camera_pose": "street"})
    assert W.camera_world_seeds(mounted) == W.camera_world_seeds(street)
    for k in range(6):
        rng_m, rng_s = W._camera_rng(mounted, k), W._camera_rng(street, k)
        _, m = W._camera_world(rng_m, 256, None, "mounted")
        _, s = W._camera_world(rng_s, 256, None, "street")
        assert m.s == s.s  # same place on the street
        assert 1.8 <= m.height <= 7.0 and abs(m.lateral) <= 5.0
        assert s.height == ROUTE_CAMERA_HEIGHT_M and abs(s.lateral) <= 1.0
        assert s.focal_scale == 1.0 and s.horizon == 0.46 and abs(s.yaw_px) <= 0.02 * 256
        assert rng_m.random() == rng_s.random()  # the rest of the camera's stream is unchanged
    with pytest.raises(ValueError, match="camera_pose"):
        W.resolve_webcam_conf({"camera_pose": "drone"})


def test_several_holdout_routes_are_one_database_of_streets(tmp_path):
    from vprscale.deep.train.places import read_route, route_scores
    from vprscale.synthetic import webcams as W

    conf = {**ARCHIVE, "n_cameras": 1, "holdout_cameras": 2, "holdout_route_frames": 10}
    one = generate_webcam_archive(conf, tmp_path / "one")
    two = generate_webcam_archive({**conf, "holdout_routes": 2}, tmp_path / "two")
    night1, night2 = (
        one["holdout_route"]["traverses"]["night"],
        two["holdout_route"]["traverses"]["night"],
    )
    assert (
        len(night2) == 20 and night2[:10] == night1 and two["holdout_route"]["route_frames"] == 10
    )
    # the first route is the one a single-route archive has, byte for byte
    assert all(
        (tmp_path / "one" / f).read_bytes() == (tmp_path / "two" / f).read_bytes() for f in night1
    )
    resolved = W.resolve_webcam_conf({**conf, "holdout_routes": 2})
    assert W.holdout_route_seed(resolved, 1) != W.holdout_route_seed(resolved, 0)
    traverses, per_route = read_route(tmp_path / "two" / "manifest.json")
    assert per_route == 10 and len(traverses["day"]) == 20
    assert read_route(tmp_path / "one" / "manifest.json")[1] == 10
    # frame 9 of route 0 and frame 0 of route 1 are neighbours by number only
    ref = np.eye(20)
    query = ref[[1, 0, 2, 3, 4, 5, 6, 7, 8, 10, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19]]
    assert route_scores(ref, query)["r1"] == 1.0  # 9 -> 10 is one frame off
    assert route_scores(ref, query, 10)["r1"] == 19 / 20  # but on the other street
    with pytest.raises(ValueError, match="holdout_routes"):
        W.resolve_webcam_conf({"holdout_routes": 0})


def test_a_route_manifest_that_does_not_split_is_named(tmp_path):
    from vprscale.deep.train.places import read_route

    files = [f"{i}.jpg" for i in range(6)]
    bad = {"holdout_route": {"route_frames": 4, "traverses": {"day": files, "night": files}}}
    (tmp_path / "manifest.json").write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="route_frames must divide"):
        read_route(tmp_path / "manifest.json")


def test_a_regenerated_archive_keeps_no_camera_of_the_last_generation(tmp_path):
    """Snakemake deletes a job's outputs (the manifest) before a rerun: a regeneration with other
    cameras used to leave the old camera folders beside the new, and curation took them as
    classes (16 old + 256 new = 272). The generator's record removes them; curation of a
    generated archive takes only the cameras its manifest lists."""
    import logging
    import shutil

    from vprscale.deep.archive import list_archive
    from vprscale.deep.curate import generated_cameras

    root = tmp_path / "arch"
    small = {**ARCHIVE, "n_cameras": 2, "images_per_camera": 2, "holdout_cameras": 0}
    first = set(generate_webcam_archive(small, root)["cameras"])
    (root / "manifest.json").unlink()  # as Snakemake does before rerunning the job
    second = set(generate_webcam_archive({**small, "n_cameras": 3}, root)["cameras"])
    assert first - second, "the test needs cameras that the second generation does not have"
    on_disk = {p.name for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")}
    assert on_disk == second
    # a stale folder (an archive written before the record existed) is not curated
    stale = root / "00000001"
    stale.mkdir()
    (stale / "20140201_120000.jpg").write_bytes(b"")
    logger = logging.getLogger("vprscale")
    records = []
    handler = logging.Handler()
    handler.emit = records.append
    logger.addHandler(handler)
    try:
        kept = generated_cameras(root, list_archive(root))
    finally:
        logger.removeHandler(handler)
    assert {camera for camera, _ in kept} == second
    assert any("00000001" in r.getMessage() for r in records)
    shutil.rmtree(root / sorted(second)[0])
    with pytest.raises(ValueError, match="lists 1 camera.*without a folder.*regenerate"):
        generated_cameras(root, list_archive(root))
