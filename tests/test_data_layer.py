"""The data layer refuses misaligned or stale data: image lists, alignment, ground truth, config.

Each test names the case of issue 5 it covers (the numbered observations).
"""

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import write_images

from vprscale.config import ConfigError, reparse_config_overrides, validate_config
from vprscale.datasets import load_dataset
from vprscale.datasets.groundtruth import (
    frame_aligned_by_name,
    load_ground_truth,
    read_positions,
    save_ground_truth,
)
from vprscale.datasets.index import is_image_file, list_images, load_index, save_index
from vprscale.datasets.loader import DataError
from vprscale.datasets.tracking import check_inputs
from vprscale.defaults import as_int
from vprscale.eval.evaluate import check_matches_fit
from vprscale.match.matchfile import Matches
from vprscale.match.similarity import TopK
from vprscale.synthetic import render_route_benchmark


def gp_config(root: Path, **gt) -> dict:
    config = {
        "datasets": {
            "gp": {
                "kind": "gardens_point",
                "root": str(root),
                "pairs": [{"reference": "day_left", "query": "day_right"}],
                **({"ground_truth": gt} if gt else {}),
            }
        }
    }
    return validate_config(config)


def make_gp(root: Path, n: int = 10) -> Path:
    for trav in ("day_left", "day_right", "night_right"):
        write_images(root / trav, n, suffix=".jpg", name="Image{:03d}")
    return root


# ---- case 3: one source of truth for the image list -------------------------------------------
def test_hidden_and_temporary_files_are_never_frames(tmp_path):
    write_images(tmp_path, 3, name="Image{}")
    for name in (".Image9.x1y2.tmp.png", "Image5.tmp.png", "Image6.png.part", "Image7.png~"):
        shutil.copy(tmp_path / "Image0.png", tmp_path / name)
    (tmp_path / ".empty.tmp.png").write_bytes(b"")
    assert [p.name for p in list_images(tmp_path)] == ["Image0.png", "Image1.png", "Image2.png"]
    assert is_image_file(Path("a/IMAGE10.JPG")) and not is_image_file(Path("a/.x.tmp.jpg"))


def test_generated_dataset_keeps_no_stale_frames(tmp_path):
    conf = {
        "seed": 1,
        "n_frames": 6,
        "image_size": [32, 24],
        "traverses": {"a": {"condition": "day"}, "b": {"condition": "night"}},
    }
    render_route_benchmark(conf, tmp_path)
    render_route_benchmark({**conf, "n_frames": 3}, tmp_path)
    assert sorted(p.name for p in (tmp_path / "a").glob("*.png")) == [
        "00000.png",
        "00001.png",
        "00002.png",
    ]
    # the manifest, not a glob, is the image list: a stray file in the folder is not a frame
    shutil.copy(tmp_path / "a" / "00000.png", tmp_path / "a" / "00007.png")
    dconf = {"kind": "synthetic_route", "root": str(tmp_path), "generate": conf}
    index = load_dataset("syn", dconf).index("a")
    assert index.source == "manifest" and len(index) == 3
    # a frame the manifest lists but that is gone is an error naming the manifest
    (tmp_path / "b" / "00001.png").unlink()
    with pytest.raises(
        FileNotFoundError, match=r"manifest.json lists 1 frame\(s\) of traverse 'b'"
    ):
        load_dataset("syn", dconf).index("b")


def test_index_round_trip_and_verify_detects_a_changed_frame(tmp_path):
    root = make_gp(tmp_path, 4)
    ds = load_dataset("gp", gp_config(root)["datasets"]["gp"])
    index = ds.index("day_left")
    save_index(tmp_path / "idx.json", index)
    again = load_index(tmp_path / "idx.json")
    assert again.images == index.images and again.fingerprint == index.fingerprint
    assert again.verify() == index.paths()
    frame = root / "day_left" / "Image002.jpg"
    st = frame.stat()
    os.utime(frame, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert ds.index("day_left").fingerprint != index.fingerprint
    with pytest.raises(RuntimeError, match=r"Image002.jpg \(frame of gp/day_left\) changed"):
        again.verify()


# ---- case 4: alignment is checked, not assumed ----------------------------------------------
def test_frame_aligned_traverses_of_unequal_length_are_refused(tmp_path):
    root = make_gp(tmp_path, 10)
    for i in (3, 4):
        (root / "day_right" / f"Image{i:03d}.jpg").unlink()
    ds = load_dataset("gp", gp_config(root)["datasets"]["gp"])
    with pytest.raises(DataError) as err:
        ds.ground_truth("day_left", "day_right")
    msg = str(err.value)
    assert "reference 'day_left' has 10 frames and query 'day_right' has 8" in msg
    assert "datasets.gp.ground_truth.align: name" in msg
    with pytest.raises(ConfigError, match="query 'day_right' has 8"):
        check_inputs(gp_config(root))


def test_alignment_by_file_name(tmp_path):
    root = make_gp(tmp_path, 10)
    for i in (3, 4):
        (root / "day_right" / f"Image{i:03d}.jpg").unlink()
    config = gp_config(root, type="frame_aligned", tolerance=1, align="name")
    truth = load_dataset("gp", config["datasets"]["gp"]).ground_truth("day_left", "day_right")
    assert truth.shape == (8, 10)
    # query row 3 is Image005 -> reference frame 5 (+-1)
    assert np.flatnonzero(truth.hard.toarray()[3]).tolist() == [4, 5, 6]
    assert "8/8 query names found" in truth.description
    state = check_inputs(config)
    assert state.summaries["gp", "day_left", "day_right"] == truth.description


def test_name_alignment_reports_missing_names_by_hand():
    result = frame_aligned_by_name(["a", "b", "x", "d"], ["a", "b", "c", "d"], 0, 1)
    assert result.n_aligned == 3 and result.missing_in_reference == ["x"]
    assert result.n_reference_unmatched == 1  # "c"
    hard = result.ground_truth.hard.toarray()
    assert hard.tolist() == [
        [True, False, False, False],
        [False, True, False, False],
        [False, False, False, False],
        [False, False, False, True],
    ]
    assert result.ground_truth.soft.toarray()[1].tolist() == [True, True, True, False]
    with pytest.raises(ValueError, match="two frames named 'a'"):
        frame_aligned_by_name(["a", "a"], ["a"], 0)


def test_nordland_aligns_by_name_by_default(shared_data):
    config = validate_config(
        {"datasets": {"n": {"kind": "nordland", "root": str(shared_data / "nordland_64x32")}}}
    )
    ds = load_dataset("n", config["datasets"]["n"])
    assert ds.gt_conf["align"] == "name"
    truth = ds.ground_truth("summer", "winter")
    assert truth.shape == (3576, 3576) and truth.hard.sum() == 3576 * 5 - 2 * 3
    assert "3576/3576 query names found" in truth.description


# ---- case 5: an empty ground truth is an error ---------------------------------------------
def test_a_ground_truth_without_any_true_match_is_an_error(tmp_path):
    root = make_gp(tmp_path, 4)
    (root / "gt.csv").write_text("query,reference,kind\n0,1,soft\n")
    config = gp_config(root, type="correspondence", file="gt.csv")
    ds = load_dataset("gp", config["datasets"]["gp"])
    with pytest.raises(DataError, match="reference 'day_left' -> query 'day_right': no query has"):
        ds.ground_truth("day_left", "day_right")
    with pytest.raises(ConfigError, match="no query has a true match"):
        check_inputs(config)


# ---- case 8: every file named in the config is checked before the first job ---------------------
def test_traverse_path_typo_is_found_when_the_dag_is_built(tmp_path):
    root = make_gp(tmp_path, 3)
    config = gp_config(root)
    config["datasets"]["gp"]["traverses"] = {
        "day_left": {"path": "day_left"},
        "day_right": {"path": "day_rigth"},
    }
    with pytest.raises(ConfigError, match=r"datasets.gp.traverses.day_right: .*day_rigth"):
        check_inputs(config)


def test_ground_truth_files_are_parsed_before_any_job(tmp_path):
    root = make_gp(tmp_path, 4)
    config = gp_config(root, type="correspondence", file="gt.csv")
    with pytest.raises(ConfigError, match="ground-truth file not found: .*gt.csv"):
        check_inputs(config)
    (root / "gt.csv").write_text("query,reference\n0,0\n1,x\n")
    with pytest.raises(ConfigError, match=r"gt.csv:3: query and reference must be integers"):
        check_inputs(config)
    (root / "gt.csv").write_text("query,reference\n0,0\n1,1\n")
    state = check_inputs(config)
    assert state.pair_files("gp", "day_left", "day_right") == [str(root / "gt.csv")]


def test_positions_with_nan_name_the_file_and_row(tmp_path):
    (tmp_path / "p.csv").write_text("x_m,y_m\n0,0\nnan,3\n")
    with pytest.raises(ValueError, match=r"p.csv:3: x_m,y_m must be finite numbers, got 'nan'"):
        read_positions(tmp_path / "p.csv")
    (tmp_path / "p.csv").write_text("x_m,y_m\n0,0\n1,\n")
    with pytest.raises(ValueError, match=r"p.csv:3: x_m,y_m must be numbers"):
        read_positions(tmp_path / "p.csv")


def test_positions_count_must_match_the_frames(tmp_path):
    for trav in ("a", "b"):
        write_images(tmp_path / trav, 3)
        (tmp_path / f"{trav}.csv").write_text("x_m,y_m\n0,0\n10,0\n")
    config = validate_config(
        {
            "datasets": {
                "mine": {
                    "kind": "folder",
                    "root": str(tmp_path),
                    "traverses": {t: {"path": t, "positions": f"{t}.csv"} for t in "ab"},
                    "ground_truth": {"type": "positions", "threshold_m": 5.0},
                    "pairs": [{"reference": "a", "query": "b"}],
                }
            }
        }
    )
    with pytest.raises(ConfigError, match=r"b.csv: 2 positions but 3 images in traverse 'b'"):
        check_inputs(config)


@pytest.mark.parametrize(
    ("key", "value", "expected"),
    [
        ("n_frames", 12.9, "datasets.s.generate.n_frames"),
        ("seed", True, "datasets.s.generate.seed"),
        ("n_frames", "forty", "datasets.s.generate.n_frames"),
        ("n_frame", 3, "unknown key"),
    ],
)
def test_generator_options_are_in_the_schema(key, value, expected):
    config = {"datasets": {"s": {"kind": "synthetic_route", "generate": {key: value}}}}
    with pytest.raises(ConfigError, match=expected):
        validate_config(config)


def test_generator_resolution_refuses_non_integers():
    assert as_int(4.0, "n") == 4
    for bad in (12.9, True, "forty"):
        with pytest.raises(ValueError, match="n_frames must be an integer"):
            as_int(bad, "n_frames")


def test_schema_defaults_of_the_generators_are_the_code_defaults():
    from vprscale.config import load_schema
    from vprscale.synthetic.routes import DEFAULT_ROUTE_CONF
    from vprscale.synthetic.webcams import DEFAULT_WEBCAM_CONF

    defs = load_schema()["definitions"]
    for name, code in (("route_generator", DEFAULT_ROUTE_CONF), ("webcam_generator", None)):
        code = code if code is not None else DEFAULT_WEBCAM_CONF
        props = defs[name]["properties"]
        assert set(props) == set(code), name
        for key, sub in props.items():
            if "default" in sub:
                assert sub["default"] == code[key], (name, key)


# ---- case 6: command-line overrides keep their types -----------------------------------------
def test_command_line_overrides_are_parsed_as_yaml():
    import yaml

    # what Snakemake's --config parser makes of seqslam='{sequence_length: 20}'
    config = {
        "seqslam": {"sequence_length": "20", "patch_size": 8},
        "matching": {"mode": "topk", "k": "5"},
        "methods": ["sad"],
    }
    assert yaml.load("{sequence_length: 20}", Loader=yaml.BaseLoader) == {"sequence_length": "20"}
    reparse_config_overrides(
        config, ["seqslam={sequence_length: 20}", "matching={mode: topk, k: 5}", "x=1"]
    )
    assert config["seqslam"] == {"sequence_length": 20, "patch_size": 8}
    assert config["matching"] == {"mode": "topk", "k": 5}
    # a value that did not come from the override is left alone
    config = {"seqslam": {"sequence_length": 12}}
    reparse_config_overrides(config, ["seqslam={sequence_length: 20}"])
    assert config["seqslam"] == {"sequence_length": 12}


# ---- case 1: a stale match file is named as such ----------------------------------------------
def test_a_match_file_that_does_not_fit_the_ground_truth_is_called_out_of_date(tmp_path):
    m = Matches(similarity=np.zeros((199, 200), dtype=np.float32))
    with pytest.raises(ValueError, match=r"has 199 queries, but the ground truth gt.npz has 200"):
        check_matches_fit(m, (200, 200), "sad.npz", "gt.npz")
    with pytest.raises(ValueError, match=r"out of date.*--forcerun sad.npz"):
        check_matches_fit(m, (199, 195), "sad.npz", "gt.npz")
    topk = Matches(topk=TopK(indices=np.array([[0, 7]]), scores=np.zeros((1, 2), np.float32)))
    with pytest.raises(ValueError, match="reference index 7, but the ground truth"):
        check_matches_fit(topk, (1, 5), "t.npz", "gt.npz")
    check_matches_fit(topk, (1, 8), "t.npz", "gt.npz")


def test_ground_truth_file_round_trip(tmp_path):
    from vprscale.datasets.groundtruth import frame_aligned

    truth = frame_aligned(5, 6, 1, 2)
    save_ground_truth(tmp_path / "gt.npz", truth, {"a": 1})
    back, meta = load_ground_truth(tmp_path / "gt.npz")
    assert meta == {"a": 1} and back.description == truth.description
    assert (back.hard.toarray() == truth.hard.toarray()).all()
    assert (back.soft.toarray() == truth.soft.toarray()).all()
