"""Tests of the synthetic route benchmark and webcam archive generators."""

from __future__ import annotations

import csv
import json
from datetime import datetime
from pathlib import Path

import cv2
import numpy as np
import pytest

from vprscale.synthetic import generate_webcam_archive, render_route_benchmark

N_FRAMES = 60
SIZE = [128, 96]
TOLERANCE_FRAMES = 2
ROUTE_CONF = {
    "seed": 3,
    "n_frames": N_FRAMES,
    "image_size": SIZE,
    "traverses": {
        "day": {"condition": "day"},
        "day_repeat": {"condition": "day"},
        "night": {"condition": "night"},
        "winter": {"condition": "winter"},
        "fog": {"condition": "fog"},
        "day_shifted": {"condition": "day", "lateral_offset_m": 2.5},
    },
}
WEBCAM_CONF = {
    "seed": 5,
    "n_cameras": 4,
    "images_per_camera": 25,
    "image_size": SIZE,
    "months": ["2014-02", "2014-08"],
    "black_fraction": 0.1,
    "corrupt_fraction": 0.1,
}


@pytest.fixture(scope="module")
def route(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("route")
    return out, render_route_benchmark(ROUTE_CONF, out)


@pytest.fixture(scope="module")
def webcams(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("webcams")
    return out, generate_webcam_archive(WEBCAM_CONF, out)


def read_rgb(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert image is not None, path
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def traverse_images(root: Path, manifest: dict, name: str) -> np.ndarray:
    return np.stack([read_rgb(root / rel) for rel in manifest["traverses"][name]["images"]])


def read_bytes(root: Path, rels: list[str]) -> list[bytes]:
    return [(root / rel).read_bytes() for rel in rels]


# -- route benchmark ------------------------------------------------------------------------


def test_route_layout_and_manifest(route: tuple[Path, dict]) -> None:
    root, manifest = route
    assert json.loads((root / "manifest.json").read_text()) == manifest
    assert manifest["kind"] == "synthetic_route"
    assert manifest["n_frames"] == N_FRAMES and manifest["image_size"] == SIZE
    assert set(manifest["traverses"]) == set(ROUTE_CONF["traverses"])
    for name, entry in manifest["traverses"].items():
        assert entry["n_frames"] == N_FRAMES
        assert entry["images"] == [f"{name}/{i:05d}.png" for i in range(N_FRAMES)]
        assert sorted(p.name for p in (root / name).glob("*.png")) == [
            f"{i:05d}.png" for i in range(N_FRAMES)
        ]
        image = read_rgb(root / entry["images"][-1])
        assert image.shape == (SIZE[1], SIZE[0], 3)
        with open(root / name / "positions.csv") as fh:
            rows = list(csv.reader(fh))
        assert rows[0] == ["index", "x_m", "y_m"]
        assert [int(r[0]) for r in rows[1:]] == list(range(N_FRAMES))


def test_positions_follow_the_route(route: tuple[Path, dict]) -> None:
    root, _ = route

    def positions(name: str) -> np.ndarray:
        return np.loadtxt(root / name / "positions.csv", delimiter=",", skiprows=1)[:, 1:]

    day, repeat, shifted = positions("day"), positions("day_repeat"), positions("day_shifted")
    np.testing.assert_allclose(day, repeat)
    steps = np.linalg.norm(np.diff(day, axis=0), axis=1)
    np.testing.assert_allclose(steps, 3.0, atol=0.05)
    np.testing.assert_allclose(np.linalg.norm(shifted - day, axis=1), 2.5, atol=0.01)


def test_route_is_deterministic(tmp_path: Path) -> None:
    conf = {
        "seed": 11,
        "n_frames": 6,
        "image_size": [64, 48],
        "traverses": {"a": {"condition": "day"}, "b": {"condition": "rain"}},
    }
    first = render_route_benchmark(conf, tmp_path / "first")
    second = render_route_benchmark(conf, tmp_path / "second", workers=2)  # one per traverse
    render_route_benchmark({**conf, "seed": 12}, tmp_path / "other")
    assert first == second and list(second["traverses"]) == ["a", "b"]
    assert (tmp_path / "first" / "manifest.json").read_bytes() == (
        tmp_path / "second" / "manifest.json"
    ).read_bytes()
    for name in ("a", "b"):
        rels = first["traverses"][name]["images"] + [f"{name}/positions.csv"]
        assert read_bytes(tmp_path / "first", rels) == read_bytes(tmp_path / "second", rels)
        changed = [
            not np.array_equal(read_rgb(tmp_path / "first" / r), read_rgb(tmp_path / "other" / r))
            for r in first["traverses"][name]["images"]
        ]
        assert all(changed)


def test_condition_semantics_on_pixels(route: tuple[Path, dict]) -> None:
    root, manifest = route
    rgb = {
        name: traverse_images(root, manifest, name) for name in ("day", "night", "fog", "winter")
    }
    gray = {
        name: np.stack([cv2.cvtColor(im, cv2.COLOR_RGB2GRAY) for im in images])
        for name, images in rgb.items()
    }
    assert gray["night"].mean() < 0.35 * gray["day"].mean()
    # RMS contrast above the horizon, where the scene is far enough for fog to wash it out.
    far_rows = int(0.4 * SIZE[1])
    contrast = {name: float(g[:, :far_rows].std(axis=(1, 2)).mean()) for name, g in gray.items()}
    assert contrast["fog"] < 0.75 * contrast["day"], contrast
    # Near-white: every channel at least 200 (snow, overcast sky; not a blue sky).
    white = {name: float(np.mean(images.min(axis=3) >= 200)) for name, images in rgb.items()}
    assert white["winter"] > white["day"] + 0.1, white


def raw_pixel_descriptors(images: np.ndarray) -> np.ndarray:
    """Grayscale 64x32 INTER_AREA thumbnails, z-normalised per image."""
    out = []
    for image in images:
        gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        thumb = cv2.resize(gray, (64, 32), interpolation=cv2.INTER_AREA).astype(np.float64)
        out.append(((thumb - thumb.mean()) / (thumb.std() + 1e-9)).ravel())
    return np.stack(out)


def recognition_fraction(query: np.ndarray, reference: np.ndarray) -> float:
    """Fraction of queries whose L1-nearest reference lies within the frame tolerance."""
    best = np.abs(query[:, None, :] - reference[None, :, :]).sum(axis=2).argmin(axis=1)
    return float(np.mean(np.abs(best - np.arange(len(query))) <= TOLERANCE_FRAMES))


def test_benchmark_separates_easy_from_hard(route: tuple[Path, dict]) -> None:
    root, manifest = route
    desc = {
        name: raw_pixel_descriptors(traverse_images(root, manifest, name))
        for name in ("day", "day_repeat", "night", "day_shifted")
    }
    frac = {name: recognition_fraction(desc[name], desc["day"]) for name in desc if name != "day"}
    assert frac["day_repeat"] >= 0.7, frac
    assert frac["night"] <= frac["day_repeat"] - 0.15, frac
    assert frac["day_shifted"] <= frac["day_repeat"] - 0.15, frac


def test_day_traverses_are_alike_but_not_identical(route: tuple[Path, dict]) -> None:
    root, manifest = route
    day = traverse_images(root, manifest, "day").astype(np.int16)
    repeat = traverse_images(root, manifest, "day_repeat").astype(np.int16)
    assert not any(np.array_equal(a, b) for a, b in zip(day, repeat, strict=True))


def test_route_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="n_frame"):
        render_route_benchmark({"n_frame": 3}, tmp_path)
    with pytest.raises(ValueError, match="sandstorm"):
        render_route_benchmark({"traverses": {"x": {"condition": "sandstorm"}}}, tmp_path)
    with pytest.raises(ValueError, match="offset"):
        render_route_benchmark({"traverses": {"x": {"condition": "day", "offset": 1}}}, tmp_path)
    assert not any(tmp_path.iterdir())


# -- webcam archive -------------------------------------------------------------------------


def test_webcam_layout_and_timestamps(webcams: tuple[Path, dict]) -> None:
    root, manifest = webcams
    assert json.loads((root / "manifest.json").read_text()) == manifest
    assert manifest["kind"] == "synthetic_webcams"
    assert len(manifest["cameras"]) == WEBCAM_CONF["n_cameras"]
    for camera_id, entries in manifest["cameras"].items():
        assert len(camera_id) == 8 and camera_id.isdigit()
        assert len(entries) == WEBCAM_CONF["images_per_camera"]
        assert sorted(p.name for p in (root / camera_id).iterdir()) == sorted(
            Path(e["file"]).name for e in entries
        )
        stamps = [e["timestamp"] for e in entries]
        assert stamps == sorted(stamps)
        for entry in entries:
            when = datetime.strptime(Path(entry["file"]).stem, "%Y%m%d_%H%M%S")
            assert entry["file"] == f"{camera_id}/{when:%Y%m%d_%H%M%S}.jpg"
            assert when.isoformat() == entry["timestamp"]
            assert f"{when:%Y-%m}" in WEBCAM_CONF["months"]
            assert entry["condition"] in {"day", "dusk", "night", "winter", "fog", "rain"}
            if entry["condition"] == "night":
                assert when.hour >= 18 or when.hour < 8


def test_webcam_defects_match_files(webcams: tuple[Path, dict]) -> None:
    root, manifest = webcams
    entries = [e for camera in manifest["cameras"].values() for e in camera]
    defects = [e["defect"] for e in entries]
    total = len(entries)
    assert defects.count("black") == round(WEBCAM_CONF["black_fraction"] * total)
    assert defects.count("truncated") + defects.count("garbage") == round(
        WEBCAM_CONF["corrupt_fraction"] * total
    )
    assert defects.count("truncated") >= 1 and defects.count("garbage") >= 1
    intact_sizes = []
    for entry in entries:
        data = np.fromfile(root / entry["file"], dtype=np.uint8)
        if entry["defect"] is None:
            image = cv2.imdecode(data, cv2.IMREAD_COLOR)
            assert image is not None and image.shape == (SIZE[1], SIZE[0], 3)
            assert image.mean() > 10 or entry["condition"] == "night"
            intact_sizes.append(data.size)
        elif entry["defect"] == "black":
            image = cv2.imdecode(data, cv2.IMREAD_COLOR)
            assert image is not None and image.mean() < 10
        elif entry["defect"] == "garbage":
            assert data.size == 0 or cv2.imdecode(data, cv2.IMREAD_COLOR) is None
        else:
            raw = data.tobytes()
            assert raw.startswith(b"\xff\xd8\xff") and not raw.endswith(b"\xff\xd9")
            image = cv2.imdecode(data, cv2.IMREAD_COLOR)
            assert image is None or image.shape == (SIZE[1], SIZE[0], 3)
    truncated = [(root / e["file"]).stat().st_size for e in entries if e["defect"] == "truncated"]
    assert max(truncated) < max(intact_sizes)


def test_webcam_archive_is_deterministic(tmp_path: Path) -> None:
    conf = {**WEBCAM_CONF, "n_cameras": 2, "images_per_camera": 6, "image_size": [64, 48]}
    first = generate_webcam_archive(conf, tmp_path / "first")
    second = generate_webcam_archive(conf, tmp_path / "second")
    assert first == second
    rels = [e["file"] for camera in first["cameras"].values() for e in camera]
    assert read_bytes(tmp_path / "first", rels) == read_bytes(tmp_path / "second", rels)
    other = generate_webcam_archive({**conf, "seed": conf["seed"] + 1}, tmp_path / "other")
    assert other["cameras"] != first["cameras"]


def test_webcam_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="n_camera"):
        generate_webcam_archive({"n_camera": 3}, tmp_path)
    with pytest.raises(ValueError, match="2014-13"):
        generate_webcam_archive({"months": ["2014-13"]}, tmp_path)
    assert not any(tmp_path.iterdir())


def test_webcam_weather_sets_how_often_snow_and_fog_come(tmp_path: Path) -> None:
    base = {**WEBCAM_CONF, "n_cameras": 3, "images_per_camera": 12, "image_size": [32, 24]}
    base.update(black_fraction=0.0, corrupt_fraction=0.0)
    default = generate_webcam_archive(base, tmp_path / "default")
    explicit = generate_webcam_archive(
        {
            **base,
            "snowy_cameras": 0.5,
            "snow_probability": 0.75,
            "fog_probability": 0.08,
            "rain_probability": 0.1,
        },
        tmp_path / "explicit",
    )
    assert explicit["cameras"] == default["cameras"]  # the defaults are the generator's old ones
    wet = generate_webcam_archive(
        {
            **base,
            "snowy_cameras": 1.0,
            "snow_probability": 1.0,
            "fog_probability": 1.0,
            "rain_probability": 0.0,
        },
        tmp_path / "wet",
    )
    assert list(wet["cameras"]) == list(default["cameras"])
    changed = 0
    for camera, entries in default["cameras"].items():
        for old, new in zip(entries, wet["cameras"][camera], strict=True):
            assert new["timestamp"] == old["timestamp"]  # capture times do not depend on weather
            if old["condition"] in ("night", "dusk"):
                assert new["condition"] == old["condition"]
            elif old["timestamp"][5:7] == "02":  # every camera snowy, snow always in February
                assert new["condition"] == "winter"
            else:
                assert new["condition"] == "fog"
            changed += new["condition"] != old["condition"]
    assert changed > 0


def test_webcam_weather_errors_name_the_key(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="snowy_cameras"):
        generate_webcam_archive({"snowy_cameras": 1.5}, tmp_path)
    with pytest.raises(ValueError, match="fog_probability \\+ rain_probability"):
        generate_webcam_archive({"fog_probability": 0.7, "rain_probability": 0.5}, tmp_path)
    assert not any(tmp_path.iterdir())
