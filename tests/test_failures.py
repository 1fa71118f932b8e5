"""Readable failures: one traceback per failing job (in its log), bad archives moved aside."""

import dataclasses
import hashlib
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest
import yaml
from conftest import write_images

from vprscale.datasets.download import DownloadError, fetch_dataset
from vprscale.datasets.registry import DATASETS, Download
from vprscale.log import logger, run_logged

REPO = Path(__file__).resolve().parents[1]
SNAKEFILE = REPO / "workflow" / "Snakefile"
TRACEBACK = "Traceback (most recent call last)"


pytestmark = pytest.mark.usefixtures("detach_log_handlers")


# --- run_logged --------------------------------------------------------------------------------


def _stage(conf, out):
    logger.info("working on %s", out)
    raise ValueError(f"bad value in {out}")


def test_run_logged_failure_traceback_once_in_log_and_one_line_on_terminal(tmp_path, capsys):
    log_file = tmp_path / "job.log"
    with pytest.raises(SystemExit) as exc:
        run_logged(str(log_file), _stage, {"secret_config": 1}, "out.npz")
    assert exc.value.code == 1
    assert exc.value.__context__ is None or exc.value.__suppress_context__

    err = capsys.readouterr().err
    lines = err.splitlines()
    assert TRACEBACK not in err
    assert "secret_config" not in err, "the call line with its arguments is DEBUG, log file only"
    assert "INFO vprscale] working on out.npz" in err
    errors = [line for line in lines if "ERROR" in line]
    assert errors == [line for line in lines if "bad value in out.npz" in line]
    assert len(errors) == 1
    assert "_stage failed: ValueError: bad value in out.npz" in errors[0]
    assert f"(traceback: {log_file})" in errors[0]

    log = log_file.read_text()
    assert "DEBUG vprscale] _stage({'secret_config': 1}, 'out.npz')" in log
    assert "INFO vprscale] working on out.npz" in log
    assert log.count(TRACEBACK) == 1
    assert log.count("ValueError: bad value in out.npz") == 2  # the error line and the traceback's


def test_run_logged_success_returns_and_keeps_the_terminal_quiet(tmp_path, capsys):
    log_file = tmp_path / "job.log"
    assert run_logged(str(log_file), lambda a, b: a + b, 2, b=3) == 5
    assert capsys.readouterr().err == ""
    assert "<lambda>(2, b=3)" in log_file.read_text()


def test_run_logged_without_log_file_reraises_the_original_error(capsys):
    with pytest.raises(ValueError, match="bad value in out.npz") as exc:
        run_logged(None, _stage, {"secret_config": 1}, "out.npz")
    assert exc.type is ValueError
    err = capsys.readouterr().err
    # The caller gets the exception (and its traceback) itself: nothing is logged twice.
    assert TRACEBACK not in err and "ERROR" not in err and "secret_config" not in err
    assert "working on out.npz" in err


# --- bad archives are moved aside --------------------------------------------------------------


def _dataset_dir(tmp_path: Path, traverses=("day_left", "day_right", "night_right")) -> Path:
    src = tmp_path / "src"
    for trav in traverses:
        write_images(src / "GardensPoint" / trav, 3, suffix=".jpg", name="Image{:03d}")
    return src


def _zip(tmp_path: Path, name="GardensPoint_Walking.zip", **kwargs) -> Path:
    src = _dataset_dir(tmp_path, **kwargs)
    archive = tmp_path / "served" / name
    archive.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(archive, "w") as zf:  # stored, not deflated: bytes are the files'
        for path in sorted(src.rglob("*.jpg")):
            zf.write(path, path.relative_to(src))
    return archive


def _spec(archive: Path, sha256: str | None = None, filename: str = "GardensPoint_Walking.zip"):
    return dataclasses.replace(
        DATASETS["gardens_point"], downloads=(Download(archive.as_uri(), filename, sha256),)
    )


def _assert_moved_aside(err: pytest.ExceptionInfo, placed: Path, original: bytes) -> Path:
    bad = placed.with_name(placed.name + ".bad")
    message = str(err.value)
    assert f"moved it aside to {bad}" in message
    assert "Fetch file://" in message and f"place it at {placed}" in message
    assert "datasets.gp.root" in message
    assert not placed.exists()
    assert bad.read_bytes() == original, "the bad file is kept, not deleted"
    dest = placed.parents[1]
    assert not (dest / "manifest.json").exists()
    assert not (dest / ".unpacked").exists()
    return bad


def test_html_page_at_the_download_path_is_moved_aside_and_a_rerun_downloads(tmp_path):
    archive = _zip(tmp_path)
    spec = _spec(archive)
    dest = tmp_path / "resources" / "datasets" / "gp"
    placed = dest / ".download" / "GardensPoint_Walking.zip"
    placed.parent.mkdir(parents=True)
    html = b"<!DOCTYPE html>\n<html><body>404 Not Found</body></html>\n"
    placed.write_bytes(html)
    placed.with_name(placed.name + ".bad").write_bytes(b"an older bad file")
    with pytest.raises(DownloadError, match="not a zip or tar archive.*HTML page") as err:
        fetch_dataset("gp", spec, dest)
    _assert_moved_aside(err, placed, html)

    manifest = fetch_dataset("gp", spec, dest)  # the rerun fetches the good archive
    assert (dest / "manifest.json").is_file() and placed.is_file()
    assert manifest["downloads"][0]["sha256"] == hashlib.sha256(archive.read_bytes()).hexdigest()
    assert len(list((dest / "night_right").glob("Image*.jpg"))) == 3


def test_corrupt_zip_crc_error_is_moved_aside(tmp_path):
    archive = _zip(tmp_path)
    with zipfile.ZipFile(archive) as zf:
        info = zf.infolist()[1]
    data = bytearray(archive.read_bytes())
    # Local header (30 bytes + name + extra), then the stored file's bytes: flip one of them.
    offset = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra) + 40
    data[offset] ^= 0xFF
    archive.write_bytes(bytes(data))
    dest = tmp_path / "dest"
    with pytest.raises(DownloadError, match="corrupt archive.*CRC") as err:
        fetch_dataset("gp", _spec(archive), dest)
    _assert_moved_aside(err, dest / ".download" / archive.name, bytes(data))


def test_truncated_tar_gz_is_moved_aside(tmp_path):
    src = _dataset_dir(tmp_path)
    archive = tmp_path / "served" / "GardensPoint_Walking.tar.gz"
    archive.parent.mkdir(parents=True)
    with tarfile.open(archive, "w:gz") as tf:
        tf.add(src / "GardensPoint", arcname="GardensPoint")
    truncated = archive.read_bytes()[: archive.stat().st_size // 2]
    archive.write_bytes(truncated)
    dest = tmp_path / "dest"
    with pytest.raises(DownloadError, match=r"GardensPoint_Walking.tar.gz is a corrupt archive"):
        fetch_dataset("gp", _spec(archive, filename=archive.name), dest)
    assert (dest / ".download" / "GardensPoint_Walking.tar.gz.bad").read_bytes() == truncated
    assert not (dest / ".download" / "GardensPoint_Walking.tar.gz").exists()
    assert not (dest / "manifest.json").exists()


def test_wrong_checksum_is_moved_aside(tmp_path):
    archive = _zip(tmp_path)
    dest = tmp_path / "dest"
    with pytest.raises(DownloadError, match="checksum mismatch.*expected sha256 0000") as err:
        fetch_dataset("gp", _spec(archive, "0" * 64), dest)
    _assert_moved_aside(err, dest / ".download" / archive.name, archive.read_bytes())
    digest = hashlib.sha256(archive.read_bytes()).hexdigest()
    assert fetch_dataset("gp", _spec(archive, digest), dest)["downloads"][0]["sha256"] == digest


def test_archive_without_the_layout_is_moved_aside(tmp_path):
    archive = _zip(tmp_path, traverses=("left", "right"))
    dest = tmp_path / "dest"
    with pytest.raises(
        DownloadError,
        match=r"does not have the gardens_point layout: no folder 'day_left' in it "
        r"\(expected the traverse folders day_left, day_right, night_right\)",
    ) as err:
        fetch_dataset("gp", _spec(archive), dest)
    _assert_moved_aside(err, dest / ".download" / archive.name, archive.read_bytes())
    assert not (dest / "left").exists()


# --- end to end: what the terminal shows for a failing job -------------------------------------


def test_failing_job_prints_one_line_and_no_traceback_on_the_terminal(tmp_path):
    """An HTML page placed at the download path fails the download job deterministically,
    without touching the network (a placed file is never re-downloaded)."""
    config = {"datasets": {"gp": {"kind": "gardens_point"}}, "webcams": {}, "methods": ["sad"]}
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(config))
    placed = tmp_path / "resources" / "datasets" / "gp" / ".download" / "GardensPoint_Walking.zip"
    placed.parent.mkdir(parents=True)
    placed.write_text("<html><body>Please log in</body></html>")
    cmd = [sys.executable, "-m", "snakemake", "-s", str(SNAKEFILE), "--directory", str(tmp_path)]
    cmd += ["--cores", "1", "--configfile", str(tmp_path / "config.yaml")]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    terminal = proc.stdout + proc.stderr
    assert proc.returncode != 0, terminal

    log_file = "results/logs/download_dataset/gp.log"
    errors = [line for line in terminal.splitlines() if "ERROR vprscale]" in line]
    assert len(errors) == 1, terminal
    assert "download_dataset failed: DownloadError:" in errors[0]
    assert "not a zip or tar archive" in errors[0] and "moved it aside to" in errors[0]
    assert errors[0].endswith(f"(traceback: {log_file})")
    assert TRACEBACK not in terminal, terminal
    assert "{'dataset': 'gp'" not in terminal, (
        "the call line with the arguments is for the log only"
    )
    assert f"log: {log_file}" in terminal  # Snakemake's own rule-error block names it too

    log = (tmp_path / log_file).read_text()
    assert "DEBUG vprscale] download_dataset({'dataset': 'gp', 'kind': " in log
    assert log.count("\nvprscale.datasets.download.DownloadError: ") == 1  # one traceback's end
    assert log.count("ERROR vprscale] download_dataset failed") == 1
    assert placed.with_name(placed.name + ".bad").is_file() and not placed.exists()
