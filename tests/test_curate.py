"""Tests of the curation stage: removal reasons, splits, the store layout and its reader."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

import vprscale.deep.curate as cu
from vprscale.deep.archive import check_structure, parse_timestamp
from vprscale.deep.curate import (
    COUNTS_COLUMNS,
    REASONS,
    assign_splits,
    curate_archive,
    n_validation,
    resolve_curate_conf,
)
from vprscale.deep.store import MANIFEST_COLUMNS, read_store
from vprscale.synthetic import generate_webcam_archive

SYNTHETIC_CONF = {
    "seed": 1,
    "n_cameras": 3,
    "images_per_camera": 10,
    "image_size": [64, 48],
    "black_fraction": 0.1,
    "corrupt_fraction": 0.1,
}
PAPER_MONTHS = ["2014-02", "2014-08"]
SMALL = {"size": 32, "min_images": 3}


# --------------------------------------------------------------------------------------------
# helpers and fixtures


def curate(conf: dict | None, archive: Path, out: Path, num_workers: int = 1) -> dict:
    """What the rule is given and does: the conf resolved (by the plan), then the curation."""
    return curate_archive(resolve_curate_conf(conf), archive, out, num_workers=num_workers)


def _scene(seed: int, width: int = 64, height: int = 48) -> np.ndarray:
    """A smooth random BGR scene (different seeds give clearly different frames)."""
    rng = np.random.default_rng(seed)
    low = rng.integers(0, 256, (6, 8, 3), dtype=np.uint8)
    return cv2.resize(low, (width, height), interpolation=cv2.INTER_CUBIC)


def _jpeg(image: np.ndarray, quality: int = 90) -> bytes:
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return buf.tobytes()


def _png(image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", image)
    assert ok
    return buf.tobytes()


def _grey(value: float, noise: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    frame = value + rng.normal(0.0, noise, (48, 64, 1))
    return np.clip(np.repeat(frame, 3, axis=2), 0, 255).astype(np.uint8)


def _write(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)


def _hand_archive(root: Path) -> dict[str, str | None]:
    """Write a small archive with one of every defect; return {camera/file: expected reason}
    (``None`` = kept) for the conf ``months: PAPER_MONTHS, min_images: 3``."""
    expected: dict[str, str | None] = {}
    garbage = np.random.default_rng(7).integers(0, 256, 900, dtype=np.uint8).tobytes()

    def put(rel: str, data: bytes, reason: str | None) -> None:
        _write(root / rel, data)
        expected[rel] = reason

    for day in range(1, 9):  # eight good February frames
        put(f"alpha/201402{day:02d}_120000.jpg", _jpeg(_scene(day)), None)
    good = _jpeg(_scene(100))
    put("alpha/20140210_120000.jpg", good[: len(good) * 6 // 10], "truncated")
    put("alpha/20140211_120000.png", _png(_scene(101))[:-12], "truncated")
    put("alpha/20140212_120000.jpg", _jpeg(_grey(200, 0.5)), "flat")
    put("alpha/20140213_120000.jpg", _jpeg(_grey(3, 1.5)), "black")
    put("alpha/20140214_120000.jpg", b"", "undecodable")
    put("alpha/20140215_120000.jpg", garbage, "undecodable")
    put("alpha/20140218_120000.jpg", _jpeg(_scene(1), quality=95), "duplicate")  # re-encoded
    put("alpha/20140219_120000.jpg", _jpeg(_scene(102)) + b"\x00" * 64, None)  # zero padding
    put("alpha/20140801_080000.png", _png(_scene(103)), None)
    put("alpha/notes.txt", b"camera moved on 2014-02-09\n", "not_an_image")
    put("alpha/20140501_120000.jpg", _jpeg(_scene(104)), "month")
    put("alpha/20140502_120000.jpg", garbage, "month")  # never read: the month decides
    put("alpha/frame_0007.jpg", _jpeg(_scene(105)), None)  # undated: kept (keep_undated)
    # skipped silently: hidden, temporary, a sub-folder
    _write(root / "alpha/.20140216_120000.tmp.jpg", _jpeg(_scene(106)))
    _write(root / "alpha/20140217_120000.jpg.part", _jpeg(_scene(107)))
    _write(root / "alpha/thumbs/20140220_120000.jpg", _jpeg(_scene(108)))

    for day in range(1, 7):
        put(f"beta/201408{day:02d}_100000.jpg", _jpeg(_scene(200 + day)), None)
    # a broken camera: one frame again and again (byte-identical and re-encoded)
    frame = _scene(300)
    put("broken/20140201_000000.jpg", _jpeg(frame), "too_few")
    for day in range(2, 5):
        put(f"broken/201402{day:02d}_000000.jpg", _jpeg(frame), "duplicate")
    put("broken/20140205_000000.jpg", _jpeg(frame, quality=95), "duplicate")
    # a camera with fewer than min_images good images
    put("gamma/20140201_000000.jpg", _jpeg(_scene(400)), "too_few")
    put("gamma/20140202_000000.jpg", _jpeg(_scene(401)), "too_few")
    _write(root / "README.txt", b"not a camera\n")  # top-level files are ignored
    (root / ".snakemake").mkdir()  # hidden folders are no cameras
    return expected


def _read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _rel(source: str, archive: Path) -> str:
    return Path(source).relative_to(archive).as_posix()


@pytest.fixture
def hand(tmp_path: Path) -> tuple[Path, dict[str, str | None]]:
    archive = tmp_path / "archive"
    return archive, _hand_archive(archive)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("synthetic_webcams")
    return root, generate_webcam_archive(SYNTHETIC_CONF, root)


# --------------------------------------------------------------------------------------------
# removal reasons


def test_hand_archive_removes_exactly_the_defects(hand, tmp_path):
    archive, expected = hand
    out = tmp_path / "store"
    result = curate({**SMALL, "months": PAPER_MONTHS}, archive, out)

    removed = {_rel(r["source"], archive): r["reason"] for r in _read_csv(out / "removed.csv")}
    manifest = _read_csv(out / "manifest.csv")
    kept = {_rel(r["source"], archive) for r in manifest}
    assert removed == {k: v for k, v in expected.items() if v is not None}
    assert kept == {k for k, v in expected.items() if v is None}
    assert all(r["detail"] for r in _read_csv(out / "removed.csv"))
    assert result["removed"]["undecodable"] == 2 and result["removed"]["truncated"] == 2

    # cameras in natural order; dropped cameras get no class
    classes = _read_csv(out / "classes.csv")
    assert [(c["class_index"], c["camera"]) for c in classes] == [("0", "alpha"), ("1", "beta")]
    assert result["n_classes"] == 2 and result["n_cameras_dropped"] == 2

    counts = {r["camera"]: r for r in _read_csv(out / "counts.csv")}
    assert list(counts) == ["alpha", "beta", "broken", "gamma"]
    for row in counts.values():
        assert int(row["total"]) == int(row["kept"]) + sum(int(row[r]) for r in REASONS)
        assert int(row["kept"]) == int(row["train"]) + int(row["val"])
    assert counts["broken"]["duplicate"] == "4" and counts["broken"]["too_few"] == "1"
    assert counts["alpha"]["total"] == str(sum(k.startswith("alpha/") for k in expected))

    timestamps = {_rel(r["source"], archive): r["timestamp"] for r in manifest}
    assert timestamps["alpha/20140201_120000.jpg"] == "2014-02-01T12:00:00"
    assert timestamps["alpha/frame_0007.jpg"] == ""


def test_keep_undated_false_removes_undated_files(hand, tmp_path):
    archive, _ = hand
    out = tmp_path / "store"
    curate({**SMALL, "months": PAPER_MONTHS, "keep_undated": False}, archive, out)
    removed = {_rel(r["source"], archive): r for r in _read_csv(out / "removed.csv")}
    assert removed["alpha/frame_0007.jpg"]["reason"] == "month"
    assert "keep_undated" in removed["alpha/frame_0007.jpg"]["detail"]


def test_no_months_keeps_every_month(hand, tmp_path):
    archive, _ = hand
    out = tmp_path / "store"
    curate(SMALL, archive, out)
    kept = {_rel(r["source"], archive) for r in _read_csv(out / "manifest.csv")}
    assert "alpha/20140501_120000.jpg" in kept
    removed = {_rel(r["source"], archive): r["reason"] for r in _read_csv(out / "removed.csv")}
    assert removed["alpha/20140502_120000.jpg"] == "undecodable"


def test_synthetic_archive_planted_defects(synthetic, tmp_path):
    root, manifest = synthetic
    planted = {
        e["file"]: {"black": "black", "truncated": "truncated", "garbage": "undecodable"}[
            e["defect"]
        ]
        for entries in manifest["cameras"].values()
        for e in entries
        if e["defect"]
    }
    assert set(planted.values()) == {"black", "truncated", "undecodable"}
    out = tmp_path / "store"
    result = curate({"size": 32, "min_images": 2}, root, out, num_workers=2)
    removed = {_rel(r["source"], root): r["reason"] for r in _read_csv(out / "removed.csv")}
    assert removed == planted
    assert result["n_classes"] == SYNTHETIC_CONF["n_cameras"]
    assert result["n_train"] + result["n_val"] == 30 - len(planted)


# --------------------------------------------------------------------------------------------
# splits


def test_n_validation_rules():
    conf = resolve_curate_conf(None)
    assert [n_validation(n, conf) for n in (1, 2, 5, 10, 14, 15, 25, 550)] == [
        0, 1, 1, 1, 1, 2, 3, 55,
    ]  # fmt: skip
    assert n_validation(10, resolve_curate_conf({"val_fraction": 0.0})) == 0
    counted = resolve_curate_conf({"val_count": 3, "val_fraction": 0.5})
    assert [n_validation(n, counted) for n in (1, 2, 3, 4, 100)] == [0, 1, 2, 3, 3]
    assert n_validation(10, resolve_curate_conf({"val_count": 0})) == 0


def test_assign_splits_deterministic_and_capped():
    conf = resolve_curate_conf({"seed": 4})
    labels = assign_splits(50, "cam", conf)
    assert labels == assign_splits(50, "cam", conf)
    assert labels.count("val") == 5 and labels.count("train") == 45
    assert labels != assign_splits(50, "cam", resolve_curate_conf({"seed": 5}))
    assert labels != assign_splits(50, "other", conf)
    capped = assign_splits(50, "cam", resolve_curate_conf({"seed": 4, "max_train_per_camera": 20}))
    assert capped.count("train") == 20 and capped.count("val") == 5 and capped.count("") == 25
    # the caps keep a subset of the uncapped split, never move an image between splits
    assert all(c in ("", u) for c, u in zip(capped, labels, strict=True))
    vcap = assign_splits(50, "cam", resolve_curate_conf({"seed": 4, "max_val_per_camera": 2}))
    assert vcap.count("val") == 2 and vcap.count("train") == 45


def test_split_of_the_store_is_deterministic(synthetic, tmp_path):
    root, _ = synthetic
    conf = {"size": 16, "min_images": 2, "val_fraction": 0.3}
    curate(conf, root, tmp_path / "a")
    curate(conf, root, tmp_path / "b", num_workers=2)
    curate({**conf, "seed": 1}, root, tmp_path / "c")
    a, b, c = (_read_csv(tmp_path / x / "manifest.csv") for x in "abc")
    assert a == b
    assert [r["image"] for r in a] == [r["image"] for r in c]
    assert [r["split"] for r in a] != [r["split"] for r in c]
    for rows in (a, c):
        per_camera: dict[str, list[str]] = {}
        for r in rows:
            per_camera.setdefault(r["camera"], []).append(r["split"])
        for splits in per_camera.values():
            assert splits.count("val") == max(1, round(0.3 * len(splits) + 1e-9))


def test_caps_report_over_cap(hand, tmp_path):
    archive, _ = hand
    out = tmp_path / "store"
    conf = {**SMALL, "max_train_per_camera": 4, "max_val_per_camera": 1, "val_count": 2}
    result = curate(conf, archive, out)
    classes = {c["camera"]: c for c in _read_csv(out / "classes.csv")}
    assert classes["alpha"]["n_train"] == "4" and classes["alpha"]["n_val"] == "1"
    over = [r for r in _read_csv(out / "removed.csv") if r["reason"] == "over_cap"]
    assert len(over) == result["removed"]["over_cap"] > 0
    assert all("max_" in r["detail"] for r in over)
    stored = {p.name for p in (out / "images" / "alpha").iterdir()}
    assert len(stored) == 5  # images beyond a cap are not written


# --------------------------------------------------------------------------------------------
# the store


def test_store_layout_default_size(hand, tmp_path):
    archive, _ = hand
    out = tmp_path / "store"
    result = curate({"min_images": 3}, archive, out)
    assert result["size"] == 256
    store = json.loads((out / "store.json").read_text())
    assert set(store) == {
        "kind",
        "size",
        "n_classes",
        "n_train",
        "n_val",
        "conf",
        "archive",
        "content",
    }
    assert store["kind"] == "curated" and store["archive"] == str(archive)
    assert store["conf"] == resolve_curate_conf({"min_images": 3})
    with open(out / "manifest.csv", newline="") as fh:
        assert tuple(next(csv.reader(fh))) == MANIFEST_COLUMNS
    with open(out / "counts.csv", newline="") as fh:
        assert tuple(next(csv.reader(fh))) == COUNTS_COLUMNS
    manifest = _read_csv(out / "manifest.csv")
    assert len(manifest) == store["n_train"] + store["n_val"]
    for row in manifest:
        assert row["image"] == f"images/{row['camera']}/{Path(row['source']).stem}.jpg"
        image = cv2.imread(str(out / row["image"]))
        assert image.shape == (256, 256, 3)
    assert sorted(p.name for p in (out / "images").iterdir()) == ["alpha", "beta"]
    assert not list(out.rglob(".*"))  # no temporary file left behind
    summary = (out / "summary.md").read_text()
    for word in ("duplicate", "too_few", "black_min_fraction", "256"):
        assert word in summary


def test_store_json_written_last(hand, tmp_path, monkeypatch):
    archive, _ = hand
    out = tmp_path / "store"
    curate(SMALL, archive, out)
    assert (out / "store.json").is_file()
    real_save_text = cu.save_text

    def failing_save_text(path, text):
        if Path(path).name == "summary.md":
            raise OSError("disk full")
        real_save_text(path, text)

    monkeypatch.setattr(cu, "save_text", failing_save_text)
    with pytest.raises(OSError, match="disk full"):
        curate(SMALL, archive, out)
    assert not (out / "store.json").exists()  # the old one was removed before writing
    with pytest.raises(ValueError, match="incomplete or not a curated store"):
        read_store(out)


def test_failure_while_writing_images_leaves_no_store(hand, tmp_path, monkeypatch):
    archive, expected = hand
    out = tmp_path / "store"
    curate(SMALL, archive, out)
    calls = []
    real_write = cu._write_jpeg

    def failing_write(path, image, quality):
        calls.append(path)
        if len(calls) == 3:
            raise OSError("write failed")
        real_write(path, image, quality)

    monkeypatch.setattr(cu, "_write_jpeg", failing_write)
    with pytest.raises(OSError, match="write failed"):
        curate(SMALL, archive, out)
    assert not (out / "store.json").exists() and not (out / "manifest.csv").exists()
    n_kept = sum(1 for v in expected.values() if v is None)
    assert len(list((out / "images").rglob("*.jpg"))) < n_kept  # the old images are gone
    with pytest.raises(ValueError, match="incomplete or not a curated store"):
        read_store(out)


def test_rerun_removes_stale_images(hand, tmp_path):
    archive, _ = hand
    out = tmp_path / "store"
    curate(SMALL, archive, out)
    assert (out / "images" / "beta").is_dir()
    (out / "unrelated.txt").write_text("mine")
    shutil.rmtree(archive / "beta")
    result = curate(SMALL, archive, out)
    assert not (out / "images" / "beta").exists()
    assert result["n_classes"] == 1
    assert (out / "unrelated.txt").read_text() == "mine"  # only the stage's own outputs go


def test_same_stem_different_suffix(tmp_path):
    archive = tmp_path / "archive"
    for i in range(3):
        _write(archive / "cam" / f"img{i}.jpg", _jpeg(_scene(i)))
    _write(archive / "cam" / "img0.png", _png(_scene(50)))
    out = tmp_path / "store"
    curate({"size": 16, "min_images": 2}, archive, out)
    images = sorted(r["image"] for r in _read_csv(out / "manifest.csv"))
    assert images == [
        "images/cam/img0.jpg",
        "images/cam/img0_png.jpg",
        "images/cam/img1.jpg",
        "images/cam/img2.jpg",
    ]


# --------------------------------------------------------------------------------------------
# read_store


def test_read_store_round_trip(hand, tmp_path):
    archive, _ = hand
    out = tmp_path / "store"
    result = curate(SMALL, archive, out)
    store = read_store(out)
    assert store.root == out and store.size == 32 and store.n_classes == 2
    assert store.cameras == ["alpha", "beta"]
    train, val = store.items("train"), store.items("val")
    assert len(train) == result["n_train"] and len(val) == result["n_val"]
    assert all(p.is_file() and 0 <= c < 2 for p, c in train + val)
    assert {c for _, c in val} == {0, 1}  # every kept camera has a validation image
    with pytest.raises(ValueError, match="split must be one of"):
        store.items("test")


def test_the_rule_curates_into_the_folder_of_its_output(hand, tmp_path):
    archive, _ = hand
    library = curate(SMALL, archive, tmp_path / "library")
    conf = {"curate": resolve_curate_conf(SMALL), "root": str(archive), "fingerprint": None}
    result = cu.curate(conf, {}, str(tmp_path / "rule" / "store.json"), threads=2)
    assert result == library
    for name in ("manifest.csv", "classes.csv", "removed.csv", "counts.csv", "store.json"):
        assert (tmp_path / "rule" / name).read_bytes() == (tmp_path / "library" / name).read_bytes()
    assert read_store(tmp_path / "rule").cameras == ["alpha", "beta"]


def _edit_manifest(out: Path, line: int, key: str, value: str) -> None:
    rows = _read_csv(out / "manifest.csv")
    rows[line - 2][key] = value
    with open(out / "manifest.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, MANIFEST_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("class_index", "7", "class_index 7 outside 0..1"),
        ("class_index", "x", "'x' is not an integer"),
        ("split", "test", "split 'test' is not one of"),
        ("camera", "beta", "is not class 0"),
        ("image", "images/alpha/missing.jpg", "does not exist"),
        ("image", "../archive/alpha/20140201_120000.jpg", "not a path inside the store"),
    ],
)
def test_read_store_names_the_bad_row(hand, tmp_path, key, value, message):
    archive, _ = hand
    out = tmp_path / "store"
    curate(SMALL, archive, out)
    _edit_manifest(out, 3, key, value)
    with pytest.raises(ValueError, match=message) as err:
        read_store(out)
    assert "manifest.csv: row at line 3" in str(err.value)


def test_read_store_refuses_incomplete_and_foreign_folders(hand, tmp_path):
    archive, _ = hand
    with pytest.raises(ValueError, match="incomplete or not a curated store"):
        read_store(tmp_path)
    out = tmp_path / "store"
    curate(SMALL, archive, out)
    (out / "images" / "beta" / "20140801_100000.jpg").unlink()
    with pytest.raises(ValueError, match="20140801_100000.jpg does not exist"):
        read_store(out)
    (out / "store.json").write_text(json.dumps({"kind": "synthetic_webcams"}))
    with pytest.raises(ValueError, match="not a curated store"):
        read_store(out)


# --------------------------------------------------------------------------------------------
# errors and configuration


def test_archive_errors(tmp_path):
    with pytest.raises(ValueError, match="does not exist") as err:
        curate(SMALL, tmp_path / "nowhere", tmp_path / "store")
    assert "nowhere" in str(err.value)
    flat = tmp_path / "flat"
    _write(flat / "20140201_000000.jpg", _jpeg(_scene(1)))
    with pytest.raises(ValueError, match="holds no camera folders") as err:
        curate(SMALL, flat, tmp_path / "store")
    assert str(flat) in str(err.value)


def test_output_inside_archive_is_refused(hand):
    archive, _ = hand
    with pytest.raises(ValueError, match="must lie outside the webcam archive"):
        curate(SMALL, archive, archive / "curated")
    with pytest.raises(ValueError, match="must lie outside the webcam archive"):
        curate(SMALL, archive, archive)


def test_no_camera_left(hand, tmp_path):
    archive, _ = hand
    out = tmp_path / "store"
    with pytest.raises(ValueError, match="no camera left") as err:
        curate({**SMALL, "min_images": 50, "months": PAPER_MONTHS}, archive, out)
    text = str(err.value)
    for part in ("too_few", "black 1", "duplicate 5", "min_images", "months", "removed.csv"):
        assert part in text
    assert not (out / "store.json").exists() and not (out / "manifest.csv").exists()
    assert (out / "removed.csv").is_file() and (out / "counts.csv").is_file()


@pytest.mark.parametrize(
    ("conf", "key"),
    [
        ({"size": 0}, "size"),
        ({"size": 64.5}, "size"),
        ({"jpeg_quality": 101}, "jpeg_quality"),
        ({"months": "2014-02"}, "months"),
        ({"months": ["2014-13"]}, "months"),
        ({"months": ["Feb 2014"]}, "months"),
        ({"keep_undated": "yes"}, "keep_undated"),
        ({"black_max_mean": -1}, "black_max_mean"),
        ({"black_pixel_level": 300}, "black_pixel_level"),
        ({"black_min_fraction": 1.5}, "black_min_fraction"),
        ({"flat_max_std": -0.1}, "flat_max_std"),
        ({"duplicate_max_diff": -1}, "duplicate_max_diff"),
        ({"min_images": 0}, "min_images"),
        ({"val_fraction": 1.0}, "val_fraction"),
        ({"val_count": -1}, "val_count"),
        ({"max_train_per_camera": 0}, "max_train_per_camera"),
        ({"max_val_per_camera": True}, "max_val_per_camera"),
        ({"seed": -1}, "seed"),
        ({"sizes": 64}, "sizes"),
    ],
)
def test_bad_conf_names_the_key(conf, key, tmp_path):
    with pytest.raises(ValueError, match=key):
        curate(conf, tmp_path, tmp_path / "store")


def test_conf_defaults_and_null_duplicate_check(hand, tmp_path):
    conf = resolve_curate_conf(None)
    assert conf["size"] == 256 and conf["months"] == [] and conf["keep_undated"] is True
    archive, _ = hand
    out = tmp_path / "store"
    curate({**SMALL, "duplicate_max_diff": None}, archive, out)
    reasons = {r["reason"] for r in _read_csv(out / "removed.csv")}
    assert "duplicate" not in reasons


def test_parse_timestamp():
    assert parse_timestamp("20140203_143604.jpg").isoformat() == "2014-02-03T14:36:04"
    assert parse_timestamp("2012_0104_09400.jpg").isoformat() == "2012-01-04T09:40:00"
    assert parse_timestamp("20141340_000000.jpg") is None
    assert parse_timestamp("000123.jpg") is None
    assert parse_timestamp("frame_20140203_143604.jpg") is None


def test_check_structure():
    good = _jpeg(_scene(1))
    assert check_structure(good) is None
    assert check_structure(good + b"\x00" * 10) is None
    assert check_structure(good[:-2])[0] == "truncated"
    assert check_structure(b"")[0] == "undecodable"
    png = _png(_scene(2))
    assert check_structure(png) is None
    assert check_structure(png[:-12])[0] == "truncated"
    assert check_structure(b"hello") is None  # not JPEG/PNG: left to the decoder


# --------------------------------------------------------------------------------------------
# the real archive


def test_real_archive(shared_data, tmp_path):
    archive = shared_data / "webcams"
    if not archive.is_dir():
        pytest.skip(f"real webcam archive not found at {archive}")
    out = tmp_path / "store"
    result = curate({"size": 64}, archive, out, num_workers=2)
    removed = {_rel(r["source"], archive): r for r in _read_csv(out / "removed.csv")}
    assert removed["118/20180607_143604.jpg"]["reason"] in ("undecodable", "truncated")
    assert result["n_files"] == 938
    assert result["n_classes"] >= 1
    assert result["n_files"] == result["n_train"] + result["n_val"] + sum(
        result["removed"].values()
    )
    store = read_store(out)
    assert len(store.items("train")) == result["n_train"]


def test_an_edited_image_changes_store_json(synthetic, tmp_path):
    """Issue 13.1: training reads a store through store.json. Re-curating an archive in which
    one image was replaced gave a byte-identical store.json and manifest, so a separate
    `snakemake train_all` never retrained. Now store.json carries the images' content."""
    archive = tmp_path / "archive"
    shutil.copytree(synthetic[0], archive)
    conf = resolve_curate_conf(SMALL)
    first = curate_archive(conf, archive, tmp_path / "a")
    assert curate_archive(conf, archive, tmp_path / "b")["content"] == first["content"]
    rows = read_store(tmp_path / "a").rows
    a, b = rows[0], next(r for r in rows if r.camera != rows[0].camera)
    path_a, path_b = (
        Path(r.source) if Path(r.source).is_absolute() else archive / r.source for r in (a, b)
    )
    path_a.write_bytes(path_b.read_bytes())  # another camera's good image under the same name
    edited = curate_archive(conf, archive, tmp_path / "c")
    manifest = [(tmp_path / d / "manifest.csv").read_text() for d in ("a", "c")]
    assert manifest[0] == manifest[1]  # the same rows: only the content tells them apart
    assert edited["content"] != first["content"]
    assert json.loads((tmp_path / "c" / "store.json").read_text())["content"] == edited["content"]
