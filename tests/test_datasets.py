import dataclasses
import hashlib
import zipfile

import pytest
from conftest import write_images

from vprscale.datasets import dataset_pairs, dataset_spec, load_dataset
from vprscale.datasets.download import DownloadError, fetch_dataset
from vprscale.datasets.registry import DATASETS, Download


def test_registry_has_the_papers_benchmarks():
    frames = {
        k: DATASETS[k].frames_in_paper for k in ("nordland", "st_lucia", "gardens_point", "eynsham")
    }
    assert frames == {"nordland": 1900, "st_lucia": 1000, "gardens_point": 200, "eynsham": 4789}
    for kind in frames:
        spec = DATASETS[kind]
        assert spec.pairs, kind
        for ref, query in spec.pairs:
            assert ref in spec.traverses and query in spec.traverses
        assert spec.ground_truth["type"] in ("frame_aligned", "positions", "correspondence")
        assert spec.downloads or spec.manual, f"{kind}: neither a download nor manual instructions"
    with pytest.raises(ValueError, match="unknown dataset kind 'bogus'"):
        dataset_spec("bogus")


def test_local_folder_natural_order_and_ground_truth(tmp_path):
    for trav in ("day_left", "night_right"):
        write_images(tmp_path / trav, 12, suffix=".jpg", name="Image{}")
    (tmp_path / "day_left" / "notes.txt").write_text("not an image")
    dconf = {"kind": "gardens_point", "root": str(tmp_path)}
    ds = load_dataset("gp", dconf)
    names = [p.name for p in ds.images("day_left")]
    assert names[:3] == ["Image0.jpg", "Image1.jpg", "Image2.jpg"]
    assert names[10] == "Image10.jpg" and len(names) == 12
    g = ds.ground_truth("day_left", "night_right")
    assert g.shape == (12, 12) and g.hard[5, 7] and not g.hard[5, 8]
    with pytest.raises(FileNotFoundError, match="datasets.gp.root"):
        ds.images("day_right")
    with pytest.raises(ValueError, match="no traverse 'dusk'"):
        ds.images("dusk")


def test_folder_kind_with_positions(tmp_path):
    for trav in ("a", "b"):
        write_images(tmp_path / trav, 3)
        (tmp_path / f"{trav}.csv").write_text("x_m,y_m\n0,0\n10,0\n20,0\n")
    dconf = {
        "kind": "folder",
        "root": str(tmp_path),
        "traverses": {t: {"path": t, "pattern": "*.png", "positions": f"{t}.csv"} for t in "ab"},
        "ground_truth": {"type": "positions", "threshold_m": 5.0},
        "pairs": [{"reference": "a", "query": "b"}],
    }
    ds = load_dataset("mine", dconf)
    assert dataset_pairs(dconf) == [("a", "b")]
    assert ds.ground_truth("a", "b").hard.toarray().diagonal().all()


def test_gardens_point_from_shared_data(shared_data):
    ds = load_dataset("gp", {"kind": "gardens_point", "root": str(shared_data / "gardens_point")})
    for trav in ("day_left", "day_right", "night_right"):
        images = ds.images(trav)
        assert len(images) == 200 and images[50].name == "Image050.jpg"
    assert ds.ground_truth("day_left", "night_right").hard.sum() == 200 * 5 - 2 * 3


def _zip_dataset(tmp_path):
    """A tiny Gardens Point-like archive nested one folder deep, as real archives are."""
    src = tmp_path / "src"
    for trav in ("day_left", "day_right", "night_right"):
        write_images(src / "GardensPoint" / trav, 4, suffix=".jpg", name="Image{:03d}")
    archive = tmp_path / "GardensPoint_Walking.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        for path in sorted(src.rglob("*.jpg")):
            zf.write(path, path.relative_to(src))
    return archive, hashlib.sha256(archive.read_bytes()).hexdigest()


def test_download_file_url_with_checksum(tmp_path):
    archive, digest = _zip_dataset(tmp_path)
    spec = dataclasses.replace(
        DATASETS["gardens_point"],
        downloads=(Download(archive.as_uri(), archive.name, digest),),
    )
    dest = tmp_path / "resources" / "datasets" / "gp"
    manifest = fetch_dataset("gp", spec, dest)
    assert (dest / "manifest.json").is_file()
    assert manifest["downloads"][0]["sha256"] == digest
    ds = load_dataset("gp", {"kind": "gardens_point", "root": str(dest)})
    assert len(ds.images("night_right")) == 4


def test_download_checksum_mismatch_and_dead_link_say_what_to_do(tmp_path):
    archive, _ = _zip_dataset(tmp_path)
    spec = dataclasses.replace(
        DATASETS["gardens_point"], downloads=(Download(archive.as_uri(), archive.name, "0" * 64),)
    )
    dest = tmp_path / "dest"
    with pytest.raises(DownloadError, match="checksum mismatch.*datasets.gp.root"):
        fetch_dataset("gp", spec, dest)
    assert not (dest / "manifest.json").exists()
    dead = dataclasses.replace(
        DATASETS["gardens_point"],
        downloads=(Download((tmp_path / "gone.zip").as_uri(), "gone.zip"),),
    )
    with pytest.raises(DownloadError, match=r"Fetch .*gone.zip by hand.*datasets.gp.root"):
        fetch_dataset("gp", dead, tmp_path / "dest2")
    assert not (tmp_path / "dest2" / ".download" / "gone.zip").exists()
    with pytest.raises(DownloadError, match="no public download.*datasets.nl.root"):
        fetch_dataset("nl", DATASETS["nordland"], tmp_path / "dest3")
