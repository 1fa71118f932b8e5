"""Stages run in a thread of the Snakemake process (vprscale.log.run_stage): each job's records
reach its own log file, its worker threads' too, and a failure is one line on the terminal."""

import subprocess
import sys
import threading
from pathlib import Path
from types import SimpleNamespace

import pytest

from vprscale.log import StageFailed, job_threads, logger, run_stage

TRACEBACK = "Traceback (most recent call last)"

STAGES = """
import threading
from vprscale.log import job_threads, logger

BARRIER = threading.Barrier(2, timeout=20)


def good(conf, inputs, output):
    logger.info("good job writes %s", output)
    with job_threads(2) as pool:
        list(pool.map(lambda i: logger.debug("good worker %d", i), range(3)))
    open(output, "w").write("x")


def bad(conf, inputs, output):
    logger.info("bad job starts")
    raise ValueError("the value 7 is wrong: expected 3")


def meet(conf, inputs, output, threads):
    BARRIER.wait()  # both jobs are running at once, in two threads of one process
    logger.info("job %s, %d thread(s)", conf["name"], threads)
    BARRIER.wait()
    open(output, "w").write(conf["name"])
"""

SNAKEFILE = """
from vprscale.log import run_stage

rule all:
    input: "good.txt", "bad.txt", "a.txt", "b.txt"

rule good:
    output: "good.txt"
    log: "logs/good.log"
    run:
        run_stage("stages.good", input, output, params, log, threads)

rule bad:
    output: "bad.txt"
    log: "logs/bad.log"
    run:
        run_stage("stages.bad", input, output, params, log, threads)

rule meet:
    output: "{name}.txt"
    wildcard_constraints: name="a|b"
    log: "logs/meet_{name}.log"
    params: conf=lambda w: {"name": w.name}
    run:
        run_stage("stages.meet", input, output, params, log, threads)
"""


pytestmark = pytest.mark.usefixtures("detach_log_handlers")


class Files(list):
    def items(self):
        return []


def test_run_stage_routes_concurrent_jobs_to_their_own_logs(tmp_path):
    barrier = threading.Barrier(2, timeout=20)
    sys.modules["_vprscale_test_stages"] = module = type(sys)("_vprscale_test_stages")

    def stage(conf, inputs, output):
        barrier.wait()
        logger.info("record of %s", conf["name"])
        with job_threads(2) as pool:
            list(pool.map(lambda i: logger.debug("worker %d of %s", i, conf["name"]), range(4)))
        barrier.wait()
        return conf["name"]

    module.stage = stage
    results = {}

    def job(name):
        params = SimpleNamespace(items=lambda: [("conf", {"name": name})])
        log = [str(tmp_path / f"{name}.log")]
        results[name] = run_stage(
            "_vprscale_test_stages.stage", Files(), Files([name]), params, log, 1
        )

    threads = [threading.Thread(target=job, args=(n,)) for n in ("a", "b")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results == {"a": "a", "b": "b"}
    for name, other in (("a", "b"), ("b", "a")):
        text = (tmp_path / f"{name}.log").read_text()
        assert f"record of {name}" in text and f"record of {other}" not in text
        assert all(f"worker {i} of {name}" in text for i in range(4)), text
        assert f"of {other}" not in text


def test_run_stage_failure_raises_one_line_and_logs_the_traceback(tmp_path):
    sys.modules["_vprscale_test_fail"] = module = type(sys)("_vprscale_test_fail")

    def stage(conf, inputs, output):
        raise ValueError("the value 7 is wrong: expected 3")

    stage.__qualname__ = "stage"
    module.stage = stage
    log = tmp_path / "f.log"
    params = SimpleNamespace(items=lambda: [])
    with pytest.raises(StageFailed) as exc:
        run_stage("_vprscale_test_fail.stage", Files(), Files(["o"]), params, [str(log)], 1)
    assert str(exc.value) == (
        f"stage failed: ValueError: the value 7 is wrong: expected 3  (traceback: {log})"
    )
    assert log.read_text().count(TRACEBACK) == 1
    with pytest.raises(ImportError, match="no function 'nothing' in module"):
        run_stage("_vprscale_test_fail.nothing", Files(), Files(["o"]), params, [str(log)], 1)


def test_in_process_jobs_in_a_workflow(tmp_path):
    """Two jobs run at once in one process (they wait for each other), each log is its own, a
    failing job is one ERROR line on the terminal and its traceback is in its log only."""
    (tmp_path / "stages.py").write_text(STAGES)
    (tmp_path / "Snakefile").write_text(SNAKEFILE)
    cmd = [sys.executable, "-m", "snakemake", "--cores", "4", "--force-use-threads", "-k"]
    env = {"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"}
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120, env=env)
    terminal = proc.stdout + proc.stderr
    assert proc.returncode != 0, terminal
    assert (tmp_path / "a.txt").read_text() == "a" and (tmp_path / "b.txt").read_text() == "b"
    assert (tmp_path / "good.txt").is_file() and not (tmp_path / "bad.txt").exists()
    for name, other in (("a", "b"), ("b", "a")):
        text = (tmp_path / "logs" / f"meet_{name}.log").read_text()
        assert f"job {name}, 1 thread(s)" in text and f"job {other}" not in text
    good = (tmp_path / "logs" / "good.log").read_text()
    assert all(f"good worker {i}" in good for i in range(3)) and "bad job" not in good
    errors = [line for line in terminal.splitlines() if "ERROR vprscale]" in line]
    assert len(errors) == 1, terminal
    assert errors[0].endswith(
        "bad failed: ValueError: the value 7 is wrong: expected 3  (traceback: logs/bad.log)"
    )
    assert TRACEBACK not in terminal, terminal
    assert (tmp_path / "logs" / "bad.log").read_text().count(TRACEBACK) == 1


QUIET_SNAKEFILE = """
import threading, time

if config.get("fix"):
    from vprscale.scheduler_fix import quiet_reevaluation

    assert quiet_reevaluation()


def started():
    return int(threading.Thread(target=lambda: None).name.split("-")[1].split(" ")[0])


rule all:
    input: "wait.txt", expand("later/{i}.txt", i=range(5))

rule quick:
    output: "q/{i}.txt"
    priority: 2
    run:
        open(output[0], "w").write("q")

rule later:  # ready all along, waiting for the core while "wait" runs
    output: "later/{i}.txt"
    run:
        open(output[0], "w").write("l")

rule wait:
    input: expand("q/{i}.txt", i=range(40))
    output: "wait.txt"
    priority: 1
    run:
        before = started()  # Thread-N: N counts every thread the process started
        time.sleep(3)
        open(output[0], "w").write(str(started() - before - 1))
"""
REPO = Path(__file__).resolve().parents[1]


def _threads_while_waiting(tmp_path, fix):
    tmp_path.mkdir()
    (tmp_path / "Snakefile").write_text(QUIET_SNAKEFILE)
    cmd = [sys.executable, "-m", "snakemake", "--cores", "1", "--force-use-threads"]
    cmd += ["--config", f"fix={int(fix)}"]
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return int((tmp_path / "wait.txt").read_text())


def test_the_scheduler_stays_quiet_while_a_job_runs(tmp_path):
    """Issue 16: Snakemake's rate limiter starts a 1 s re-evaluation timer at the end of every
    scheduler pass, so every finished job adds a pass (and a thread) a second for the rest of
    the run, in the process the in-process jobs share. vprscale.scheduler_fix keeps one
    re-evaluation pending at most: counted as the threads the process starts in a 3 s job."""
    assert _threads_while_waiting(tmp_path / "snakemake", fix=False) >= 60  # ~40 chains x 3 s
    assert _threads_while_waiting(tmp_path / "fixed", fix=True) <= 4  # one chain: ~3 timers
    snakefile = (REPO / "workflow" / "Snakefile").read_text()
    assert "\nquiet_reevaluation()\n" in snakefile  # the workflow applies it
