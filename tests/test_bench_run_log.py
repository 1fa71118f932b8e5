"""bench/bench_run_log.py: the wall-time breakdown read from a Snakemake log, on a hand-made log
in Snakemake 9's format (two overlapping training jobs, small jobs, an unfinished one)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parents[1] / "bench" / "bench_run_log.py"
_spec = importlib.util.spec_from_file_location("bench_run_log", _PATH)
brl = importlib.util.module_from_spec(_spec)
sys.modules["bench_run_log"] = brl  # dataclasses look their module up
_spec.loader.exec_module(brl)


def _start(t: str, rule: str, jobid: int, local: bool = True) -> str:
    return (
        f"[Thu Dec 24 {t} 2026]\n{'local' if local else ''}rule {rule}:\n"
        f"    output: results/x{jobid}\n    jobid: {jobid}\n    threads: 1\n"
    )


def _end(t: str, rule: str, jobid: int) -> str:
    return f"[Thu Dec 24 {t} 2026]\nFinished jobid: {jobid} (Rule: {rule})\n1 of 9 steps done\n"


LOG = "".join(
    [
        "Building DAG of jobs...\n",
        _start("10:00:00", "render", 1),
        _end("10:00:10", "render", 1),
        _start("10:00:10", "train_model", 2),
        _start("10:00:20", "train_model", 3, local=False),
        _end("10:01:10", "train_model", 2),  # training covers 10:00:10 .. 10:01:30: 80 s
        _start("10:01:10", "encode", 4),
        _end("10:01:30", "train_model", 3),
        _end("10:01:15", "encode", 4),
        _start("10:01:30", "encode", 5),
        _end("10:01:40", "encode", 5),
        _start("10:01:40", "auc_table", 6),  # never finished
    ]
)


def test_breakdown_of_a_hand_made_log(tmp_path, capsys):
    jobs = brl.parse_log(LOG)
    assert sorted(jobs) == [1, 2, 3, 4, 5, 6]
    assert jobs[3].rule == "train_model" and jobs[3].seconds == 70
    assert jobs[6].end is None
    s = brl.summarise(jobs, ("train_model",))
    assert s["jobs"] == 5 and s["unfinished"] == 1
    assert s["wall"] == 100  # 10:00:00 .. 10:01:40
    assert s["excluded"] == 80  # the union of the two training jobs, not their sum (130)
    assert s["rules"] == {"render": [10.0], "train_model": [60.0, 70.0], "encode": [5.0, 10.0]}
    log = tmp_path / "run.snakemake.log"
    log.write_text(LOG)
    assert brl.main([str(log), "--top", "2"]) == 0
    out = capsys.readouterr().out
    assert "wall time less those                        20 s" in out
    assert "encode" in out and "    70 s  train_model" in out


def test_intervals_union():
    from datetime import datetime, timedelta

    t0 = datetime(2026, 12, 24)

    def iv(a, b):
        return (t0 + timedelta(seconds=a), t0 + timedelta(seconds=b))

    assert brl.covered_seconds([]) == 0
    assert brl.covered_seconds([iv(0, 10), iv(5, 20), iv(30, 31), iv(31, 40)]) == 30


def test_a_log_without_finished_jobs_is_refused():
    with pytest.raises(ValueError, match="no finished job"):
        brl.summarise(brl.parse_log(_start("10:00:00", "x", 1)), ())
