"""Every input is tracked: edits to local folders, ground-truth files and the generator config
rerun exactly the jobs that depend on them (checked by dry run), and command-line overrides work.

Covers cases 1, 2, 3 and 6 of issue 5 end to end through Snakemake.
"""

import os
import re
import shutil

import numpy as np
import pytest
import yaml
from conftest import write_images
from test_workflow import read_table, snakemake, write_config

from vprscale.io import write_image

JOB = re.compile(r"^(?:local)?rule (\w+):\n(.*?)(?=^\S|\Z)", re.S | re.M)


def scheduled(proc) -> set[tuple[str, tuple[str, ...]]]:
    """(rule, sorted wildcard values) of every job a dry run would run."""
    jobs = set()
    for rule, body in JOB.findall(proc.stdout + proc.stderr):
        m = re.search(r"^\s+wildcards: (.*)$", body, re.M)
        values = () if m is None else tuple(kv.split("=", 1)[1] for kv in m.group(1).split(", "))
        jobs.add((rule, values))
    return jobs


def data_jobs(proc) -> set[tuple[str, tuple[str, ...]]]:
    """The scheduled jobs of the per-traverse and per-pair stages (not tables and figures)."""
    stages = {
        "index_traverse",
        "ground_truth",
        "seqslam_preprocess",
        "sad_difference",
        "match_sad",
        "match_seqslam",
        "evaluate",
    }
    return {job for job in scheduled(proc) if job[0] in stages}


def report_jobs(proc) -> set[tuple[str, tuple[str, ...]]]:
    """The scheduled table, figure and target jobs."""
    return scheduled(proc) - data_jobs(proc)


def downstream(dataset, *pairs):
    """The table and figure jobs that follow a change of ``pairs`` of ``dataset``."""
    return {
        ("dataset_table", (dataset,)),
        ("summary", (dataset,)),
        ("report_landing", (dataset,)),
        ("auc_table", ()),
        ("all", ()),
        *(("pr_figure", (dataset, ref, query)) for ref, query in pairs),
        *(("similarity_figure", (dataset, ref, query)) for ref, query in pairs),
    }


def pair_jobs(dataset, reference, query, traverse=None):
    jobs = {
        ("ground_truth", (dataset, reference, query)),
        ("sad_difference", (dataset, reference, query)),
        ("match_sad", (dataset, reference, query)),
        ("evaluate", (dataset, reference, query, "sad")),
    }
    if traverse:
        jobs |= {
            ("index_traverse", (dataset, traverse)),
            ("seqslam_preprocess", (dataset, traverse)),
        }
    return jobs


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    work = tmp_path_factory.mktemp("tracked")
    data = work / "data"
    for trav in ("day_left", "day_right", "night_right"):
        write_images(data / trav, 12, size=(64, 48), suffix=".jpg", name="Image{:03d}")
    for trav in ("a", "b"):
        write_images(data / "corr" / trav, 8, size=(64, 48), name=f"{trav}{{}}")
    (data / "corr" / "gt.csv").write_text(
        "query,reference\n" + "".join(f"{i},{i}\n" for i in range(8))
    )
    config = {
        "datasets": {
            "loc": {
                "kind": "gardens_point",
                "root": str(data),
                "ground_truth": {"type": "frame_aligned", "tolerance": 1, "align": "name"},
                "pairs": [
                    {"reference": "day_left", "query": "night_right"},
                    {"reference": "day_left", "query": "day_right"},
                ],
            },
            "corr": {
                "kind": "folder",
                "root": str(data / "corr"),
                "traverses": {"a": {"path": "a"}, "b": {"path": "b"}},
                "ground_truth": {"type": "correspondence", "file": "gt.csv"},
                "pairs": [{"reference": "a", "query": "b"}],
            },
        },
        "webcams": {},
        "methods": ["sad"],
    }
    write_config(work, config)
    snakemake(work)
    return work


def test_edited_added_and_removed_images_rerun_exactly_their_dependants(local_run):
    work, data = local_run, local_run / "data"
    assert "Nothing to be done" in (lambda p: p.stdout + p.stderr)(snakemake(work, "-n"))

    # edit one frame of the query-only traverse: only pair (day_left, night_right)
    frame = data / "night_right" / "Image005.jpg"
    st = frame.stat()
    write_image(frame, np.full((48, 64, 3), 77, np.uint8))
    os.utime(frame, ns=(st.st_atime_ns, st.st_mtime_ns))  # even with the old mtime
    dry = snakemake(work, "-n")
    assert data_jobs(dry) == pair_jobs("loc", "day_left", "night_right", "night_right")
    assert report_jobs(dry) == downstream("loc", ("day_left", "night_right"))
    snakemake(work)

    # add one frame to day_right: only pair (day_left, day_right); it has no counterpart
    shutil.copy(data / "day_right" / "Image000.jpg", data / "day_right" / "Image012.jpg")
    dry = snakemake(work, "-n")
    assert data_jobs(dry) == pair_jobs("loc", "day_left", "day_right", "day_right")
    snakemake(work)
    rows = {(r["dataset"], r["query"]): r for r in read_table(work / "results/tables/auc.csv")}
    assert rows["loc", "day_right"]["n_queries"] == "13"
    assert rows["loc", "day_right"]["n_queries_with_match"] == "12"

    # remove one: the same jobs, and the table follows
    (data / "day_right" / "Image003.jpg").unlink()
    dry = snakemake(work, "-n")
    assert data_jobs(dry) == pair_jobs("loc", "day_left", "day_right", "day_right")
    snakemake(work)
    rows = {(r["dataset"], r["query"]): r for r in read_table(work / "results/tables/auc.csv")}
    assert rows["loc", "day_right"]["n_queries"] == "12"
    assert rows["loc", "night_right"]["n_queries"] == "12"

    # a temporary file left in a traverse folder is not a frame: nothing to do
    shutil.copy(data / "day_left" / "Image000.jpg", data / "day_left" / ".Image000.x.tmp.jpg")
    (data / "day_left" / ".Image001.y.tmp.jpg").write_bytes(b"")
    assert data_jobs(snakemake(work, "-n")) == set()


def test_a_replaced_ground_truth_file_reruns_ground_truth_and_evaluation(local_run):
    work, gt = local_run, local_run / "data" / "corr" / "gt.csv"
    snakemake(work)
    old = gt.stat()
    gt.write_text("query,reference\n" + "".join(f"{i},{(i + 1) % 8}\n" for i in range(8)))
    os.utime(gt, ns=(old.st_atime_ns, old.st_mtime_ns - 10**9))  # older than every result
    dry = snakemake(work, "-n")
    assert data_jobs(dry) == {
        ("ground_truth", ("corr", "a", "b")),
        ("evaluate", ("corr", "a", "b", "sad")),
    }
    assert report_jobs(dry) == downstream("corr", ("a", "b"))
    snakemake(work)
    assert data_jobs(snakemake(work, "-n")) == set()


def test_a_traverse_of_unequal_length_stops_before_any_job(local_run, tmp_path):
    shutil.copytree(local_run / "data", tmp_path / "data")
    (tmp_path / "data" / "night_right" / "Image004.jpg").unlink()
    config = yaml.safe_load((local_run / "config.yaml").read_text())
    config["datasets"]["loc"]["root"] = str(tmp_path / "data")
    config["datasets"]["corr"]["root"] = str(tmp_path / "data" / "corr")
    config["datasets"]["loc"]["ground_truth"]["align"] = "index"
    write_config(tmp_path, config)
    proc = snakemake(tmp_path, "-n", check=False)
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0
    n_left = len(list((tmp_path / "data" / "day_left").glob("Image*.jpg")))
    assert f"reference 'day_left' has {n_left} frames and query 'night_right' has 11" in out
    assert "datasets.loc.ground_truth.align: name" in out
    assert not (tmp_path / "results").exists()


def test_lowering_n_frames_leaves_no_stale_frames(tmp_path):
    config = {
        "datasets": {
            "syn": {
                "kind": "synthetic_route",
                "generate": {
                    "seed": 2,
                    "n_frames": 10,
                    "image_size": [64, 48],
                    "traverses": {"day": {"condition": "day"}, "night": {"condition": "night"}},
                },
            }
        },
        "webcams": {},
        "methods": ["sad"],
    }
    write_config(tmp_path, config)
    snakemake(tmp_path)
    config["datasets"]["syn"]["generate"]["n_frames"] = 6
    write_config(tmp_path, config)
    snakemake(tmp_path)
    (row,) = read_table(tmp_path / "results" / "tables" / "auc.csv")
    assert row["n_queries"] == "6"
    assert len(list((tmp_path / "resources/datasets/syn/night").glob("*.png"))) == 6


def test_command_line_overrides_keep_their_types(local_run):
    for override, rule in (
        ("seqslam={sequence_length: 20, patch_size: 4}", "seqslam_preprocess"),
        ("matching={mode: topk, k: 3}", "match_sad"),
    ):
        proc = snakemake(local_run, "-n", "--config", override)
        assert rule in {job[0] for job in scheduled(proc)}, override
