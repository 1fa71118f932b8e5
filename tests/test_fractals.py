"""Tests of the FractalDB-style pre-training store generator."""

from __future__ import annotations

import csv
import itertools
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from vprscale.deep import store as curated_store
from vprscale.deep.store import content_fingerprint, read_store
from vprscale.synthetic import fractals, generate_fractal_store
from vprscale.synthetic.fractals import (
    FILL_POINTS,
    IFS,
    chaos_game,
    filling_rate,
    generate_fractals,
    ifs_filling_rate,
    merge_fractal_conf,
    render_points,
)

N_CLASSES, N_TRAIN, N_VAL, SIZE = 4, 5, 1, 64
TINY = {
    "seed": 3,
    "n_classes": N_CLASSES,
    "images_per_class": N_TRAIN,
    "val_per_class": N_VAL,
    "size": SIZE,
    "n_points": 4000,
}
SIERPINSKI = IFS(
    np.array([[0.5, 0, 0, 0.5, 0, 0], [0.5, 0, 0, 0.5, 0.5, 0], [0.5, 0, 0, 0.5, 0, 0.5]]),
    np.full(3, 1 / 3),
)


def generate(conf: dict, out: Path, num_workers: int | None = None) -> dict:
    """What the rule is given and does: the conf merged (by the plan), then the store."""
    return generate_fractal_store(merge_fractal_conf(conf), out, num_workers=num_workers)


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("fractals")
    return out, generate(TINY, out, num_workers=2)


def read_csv(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        return list(reader.fieldnames or []), list(reader)


def all_bytes(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def test_layout_manifest_and_store(store):
    out, result = store
    columns, rows = read_csv(out / "manifest.csv")
    assert columns == ["image", "camera", "class_index", "split", "source", "timestamp"]
    assert len(rows) == N_CLASSES * (N_TRAIN + N_VAL)
    for k in range(N_CLASSES):
        name = f"fractal_{k:04d}"
        mine = [r for r in rows if r["camera"] == name]
        assert [r["image"] for r in mine] == [
            f"images/{name}/{i:04d}.jpg" for i in range(N_TRAIN + N_VAL)
        ]
        assert {r["class_index"] for r in mine} == {str(k)}
        assert [r["split"] for r in mine] == ["train"] * N_TRAIN + ["val"] * N_VAL
        assert [r["source"] for r in mine] == [
            f"ifs:{name}:{i:04d}" for i in range(N_TRAIN + N_VAL)
        ]
        assert {r["timestamp"] for r in mine} == {""}
    for row in rows:
        image = cv2.imread(str(out / row["image"]), cv2.IMREAD_UNCHANGED)
        assert image is not None and image.shape == (SIZE, SIZE, 3) and image.dtype == np.uint8
        assert 5 < image.mean() < 250  # a shape on black, neither empty nor saturated
    assert sorted(p.name for p in (out / "images").iterdir()) == [
        f"fractal_{k:04d}" for k in range(N_CLASSES)
    ]

    columns, classes = read_csv(out / "classes.csv")
    assert columns == ["class_index", "camera", "n_train", "n_val"]
    assert classes == [
        {"class_index": str(k), "camera": f"fractal_{k:04d}", "n_train": "5", "n_val": "1"}
        for k in range(N_CLASSES)
    ]

    stored = json.loads((out / "store.json").read_text())
    assert stored == result
    assert {k: v for k, v in stored.items() if k != "content"} == {
        "kind": "curated",
        "source": "fractal",
        "size": SIZE,
        "n_classes": N_CLASSES,
        "n_train": N_CLASSES * N_TRAIN,
        "n_val": N_CLASSES * N_VAL,
        "conf": merge_fractal_conf(TINY),
    }
    # the content fingerprint: the manifest and every image's bytes, in manifest order
    manifest = (out / "manifest.csv").read_text()
    assert stored["content"] == content_fingerprint(out, manifest, read_store(out).rows)
    ifs = json.loads((out / "ifs.json").read_text())
    assert [c["camera"] for c in ifs["classes"]] == [f"fractal_{k:04d}" for k in range(N_CLASSES)]
    for entry in ifs["classes"]:
        maps, probabilities = np.array(entry["maps"]), np.array(entry["probabilities"])
        assert maps.ndim == 2 and maps.shape[1] == 6 and 2 <= len(maps) <= 8
        assert np.all(np.abs(maps) <= 1) and probabilities.sum() == pytest.approx(1)
        assert len(entry["instances"]) == N_TRAIN + N_VAL


def test_the_rule_writes_a_store_that_training_reads(store, tmp_path):
    out, _ = store
    written = generate_fractals(merge_fractal_conf(TINY), {}, str(tmp_path / "store.json"), 2)
    assert all_bytes(tmp_path) == all_bytes(out)  # the rule's store is the library's
    assert written == json.loads((out / "store.json").read_text())
    read = read_store(tmp_path)
    assert read.n_classes == N_CLASSES and read.size == SIZE
    assert read.cameras == [f"fractal_{k:04d}" for k in range(N_CLASSES)]
    assert len(read.split("train")) == N_CLASSES * N_TRAIN
    assert len(read.split("val")) == N_CLASSES * N_VAL


def test_every_class_and_image_passes_the_filling_rate(store):
    out, _ = store
    conf = merge_fractal_conf(TINY)
    ifs_json = json.loads((out / "ifs.json").read_text())
    for k, entry in enumerate(ifs_json["classes"]):
        assert entry["fill"] >= conf["min_fill"]
        # re-rendered from ifs.json on a fresh stream: still passes (up to sampling noise)
        again = ifs_filling_rate(IFS.from_json(entry), conf["fill_grid"], np.random.default_rng(k))
        assert again >= conf["min_fill"] - 0.03
        for record in entry["instances"]:
            assert record["fill"] >= conf["min_fill"]
            assert record["parameter"] in "abcdef"
            assert 0.8 <= record["weight"] <= 1.2 and record["flip"] in range(4)


def test_same_seed_same_bytes_other_seed_differs(store, tmp_path):
    out, _ = store
    generate(TINY, tmp_path / "again", num_workers=1)
    assert all_bytes(tmp_path / "again") == all_bytes(out)
    generate({**TINY, "seed": 4}, tmp_path / "other", num_workers=2)
    first, other = all_bytes(out), all_bytes(tmp_path / "other")
    assert first.keys() == other.keys()
    images = [name for name in first if name.endswith(".jpg")]
    assert all(first[name] != other[name] for name in images)


def test_classes_differ_more_than_instances(store):
    out, _ = store
    _, rows = read_csv(out / "manifest.csv")
    thumbs = [
        cv2.resize(
            cv2.imread(str(out / r["image"]), cv2.IMREAD_GRAYSCALE), (32, 32), cv2.INTER_AREA
        ).astype(float)
        / 255
        for r in rows
    ]
    labels = [r["class_index"] for r in rows]

    def distance(a: np.ndarray, b: np.ndarray) -> float:  # instances differ by a flip
        return min(np.abs(a - f).mean() for f in (b, b[::-1], b[:, ::-1], b[::-1, ::-1]))

    within, between = [], []
    for i, j in itertools.combinations(range(len(rows)), 2):
        (within if labels[i] == labels[j] else between).append(distance(thumbs[i], thumbs[j]))
    assert np.mean(within) < 0.8 * np.mean(between)


def test_store_json_is_written_last_and_stale_output_removed(tmp_path, monkeypatch):
    out = tmp_path / "store"
    stale = out / "images" / "fractal_0099" / "0000.jpg"
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"old")
    for name in ("store.json", "manifest.csv", "classes.csv", "ifs.json"):
        (out / name).write_text("old")

    real = fractals.render_instance
    calls = []

    def failing(conf, fractal, class_index, instance):
        calls.append((class_index, instance))
        if len(calls) == 9:
            raise RuntimeError("render failed")
        return real(conf, fractal, class_index, instance)

    monkeypatch.setattr(fractals, "render_instance", failing)
    with pytest.raises(RuntimeError, match="render failed"):
        generate(TINY, out, num_workers=1)
    assert not (out / "store.json").exists()
    assert not stale.parent.exists()
    assert not any((out / n).exists() for n in ("manifest.csv", "classes.csv", "ifs.json"))
    monkeypatch.setattr(fractals, "render_instance", real)

    written = []
    writers = ((fractals, "save_json"), (curated_store, "save_json"), (curated_store, "save_text"))
    for module, name in writers:
        original = getattr(module, name)

        def record(path, obj, original=original):
            written.append(Path(path).name)
            original(path, obj)

        monkeypatch.setattr(module, name, record)
    generate(TINY, out, num_workers=1)
    assert written[-1] == "store.json" and written.count("store.json") == 1
    newest_image = max(p.stat().st_mtime_ns for p in (out / "images").rglob("*.jpg"))
    assert (out / "store.json").stat().st_mtime_ns >= newest_image


@pytest.mark.parametrize(
    ("conf", "key"),
    [
        ({"n_class": 3}, "n_class"),
        ({"seed": -1}, "seed"),
        ({"n_classes": 0}, "n_classes"),
        ({"images_per_class": 2.5}, "images_per_class"),
        ({"val_per_class": -1}, "val_per_class"),
        ({"size": 8}, "size"),
        ({"n_points": "many"}, "n_points"),
        ({"min_fill": 1.5}, "min_fill"),
        ({"min_fill": True}, "min_fill"),
        ({"fill_grid": 2}, "fill_grid"),
        ({"n_maps": [1, 4]}, "n_maps"),
        ({"n_maps": [5, 3]}, "n_maps"),
        ({"n_maps": 4}, "n_maps"),
        ({"weight_range": [0, 1.2]}, "weight_range"),
        ({"weight_range": [1.2, 0.8]}, "weight_range"),
        ({"flip": 1}, "flip"),
        ({"colour": "red"}, "colour"),
        ({"jpeg_quality": 101}, "jpeg_quality"),
    ],
)
def test_conf_errors_name_the_key(conf, key, tmp_path):
    with pytest.raises(ValueError, match=key):
        generate(conf, tmp_path)
    assert not any(tmp_path.iterdir())


def test_unreachable_min_fill_is_named(tmp_path, monkeypatch):
    monkeypatch.setattr(fractals, "MAX_CANDIDATES", 5)
    with pytest.raises(ValueError, match="min_fill"):
        generate({**TINY, "min_fill": 1.0}, tmp_path)
    assert not (tmp_path / "store.json").exists()


def test_chaos_game_and_filling_rate_on_known_shapes():
    rng = np.random.default_rng(0)
    points = chaos_game(SIERPINSKI, 30_000, rng)
    assert points.shape == (2, 30_000)
    assert np.all(points >= 0) and np.all(points <= 1) and np.all(points.sum(axis=0) <= 1)
    # Sierpinski's triangle meets 3^5 of 32^2 cells of a grid aligned with it, somewhat more
    # where the sample's bounding box (a little inside the triangle's) shifts the grid
    assert 3**5 / 32**2 <= filling_rate(points, 32) < 0.35
    square = rng.uniform(0, 1, (2, FILL_POINTS))
    assert filling_rate(square, 32) > 0.99
    line = np.stack([square[0], 2 * square[0] + 1])
    assert filling_rate(line, 32) < 0.1
    assert filling_rate(np.stack([square[0], np.ones(FILL_POINTS)]), 32) == 0.0
    divergent = IFS(np.array([[2.0, 0, 0, 2.0, 1, 0], [2.0, 0, 0, -2.0, 0, 1]]), np.full(2, 0.5))
    assert ifs_filling_rate(divergent, 32, rng) == 0.0


def test_render_points_flips_and_colour():
    points = chaos_game(SIERPINSKI, 5000, np.random.default_rng(1))
    plain = render_points(points, 48, np.random.default_rng(2))
    assert plain.shape == (48, 48, 3) and np.array_equal(plain[..., 0], plain[..., 2])
    assert plain[2:24, 26:46].max() == 0  # the triangle's empty upper-right half (y is up)
    both = render_points(points, 48, np.random.default_rng(2), (255, 0, 0), flip=3)
    assert np.array_equal(both[..., 0], plain[::-1, ::-1, 0]) and both[..., 1:].max() == 0
