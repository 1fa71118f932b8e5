"""Where a workflow run's wall time went, read from its Snakemake log.

    python bench/bench_run_log.py [LOG] [--exclude train_model] [--top 10]

``LOG`` is a ``.snakemake/log/*.snakemake.log`` (default: the newest one under the current
directory). Snakemake stamps every job's start (``rule NAME:`` ... ``jobid: N``) and end
(``Finished jobid: N (Rule: NAME)``) to the second. Printed:

- the run's wall time, first job start to last job end;
- the seconds in which at least one job of an ``--exclude`` rule ran (by default
  ``train_model``: issue 16's "wall time less training"), and the wall time less those;
- per rule: jobs, summed job seconds, and the longest job, longest sum first;
- the ``--top`` longest jobs.

Job seconds are end minus start to the second, so a job under a second counts as 0 or 1; the
sums are the log's view of the work, with the start-up of each job's interpreter in it.
"""

from __future__ import annotations

import argparse
import re
import sys
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

_STAMP = re.compile(r"^\[(\w{3} \w{3} +\d+ \d\d:\d\d:\d\d \d{4})\]$")
_RULE = re.compile(r"^(?:local)?(?:rule|checkpoint) (\S+):$")
_JOBID = re.compile(r"^\s+jobid: (\d+)$")
_FINISHED = re.compile(r"^Finished jobid: (\d+) \(Rule: (\S+)\)$")


@dataclass
class Job:
    rule: str
    start: datetime
    end: datetime | None = None

    @property
    def seconds(self) -> float:
        return (self.end - self.start).total_seconds()


def parse_log(text: str) -> dict[int, Job]:
    """Jobs by id, with start and end times, from a Snakemake log's text. A job that never
    finished (an interrupted run) keeps ``end`` None."""
    jobs: dict[int, Job] = {}
    stamp = None
    pending_rule = None
    for line in text.splitlines():
        if m := _STAMP.match(line):
            stamp = datetime.strptime(" ".join(m.group(1).split()), "%a %b %d %H:%M:%S %Y")
        elif m := _RULE.match(line):
            pending_rule = m.group(1)
        elif (m := _JOBID.match(line)) and pending_rule is not None:
            if stamp is None:
                raise ValueError(f"job {m.group(1)} ({pending_rule}) starts before any time stamp")
            jobs[int(m.group(1))] = Job(pending_rule, stamp)
            pending_rule = None
        elif m := _FINISHED.match(line):
            job = jobs.get(int(m.group(1)))
            if job is not None:
                job.end = stamp
    return jobs


def covered_seconds(intervals: list[tuple[datetime, datetime]]) -> float:
    """Seconds of the union of ``(start, end)`` intervals."""
    total, current = 0.0, None
    for start, end in sorted(intervals):
        if current is None or start > current[1]:
            if current is not None:
                total += (current[1] - current[0]).total_seconds()
            current = [start, end]
        else:
            current[1] = max(current[1], end)
    if current is not None:
        total += (current[1] - current[0]).total_seconds()
    return total


def summarise(jobs: dict[int, Job], exclude: tuple[str, ...]) -> dict:
    done = [j for j in jobs.values() if j.end is not None]
    if not done:
        raise ValueError("the log holds no finished job")
    wall = (max(j.end for j in done) - min(j.start for j in done)).total_seconds()
    excluded = covered_seconds([(j.start, j.end) for j in done if j.rule in exclude])
    rules: dict[str, list[float]] = {}
    for j in done:
        rules.setdefault(j.rule, []).append(j.seconds)
    return {
        "jobs": len(done),
        "unfinished": len(jobs) - len(done),
        "wall": wall,
        "excluded": excluded,
        "rules": rules,
        "longest": sorted(done, key=lambda j: -j.seconds),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("log", nargs="?", type=Path)
    ap.add_argument("--exclude", default="train_model", help="comma-separated rule names")
    ap.add_argument("--top", type=int, default=10)
    args = ap.parse_args(argv)
    log = args.log
    if log is None:
        logs = sorted(Path(".snakemake/log").glob("*.snakemake.log"))
        if not logs:
            sys.exit("error: no .snakemake/log/*.snakemake.log here; pass the log's path")
        log = logs[-1]
    exclude = tuple(r for r in args.exclude.split(",") if r)
    s = summarise(parse_log(log.read_text()), exclude)
    print(f"{log}: {s['jobs']} finished jobs ({s['unfinished']} unfinished)")
    print(f"wall time (first start to last end)   {s['wall']:7.0f} s")
    print(f"seconds with {'/'.join(exclude) or '-'} running   {s['excluded']:7.0f} s")
    print(f"wall time less those                   {s['wall'] - s['excluded']:7.0f} s")
    print(f"\n{'rule':38s} {'jobs':>5s} {'job s':>7s} {'max s':>6s}")
    for rule, secs in sorted(s["rules"].items(), key=lambda kv: -sum(kv[1])):
        print(f"{rule:38s} {len(secs):5d} {sum(secs):7.0f} {max(secs):6.0f}")
    print(f"\nlongest {args.top} jobs:")
    for j in s["longest"][: args.top]:
        print(f"  {j.seconds:5.0f} s  {j.rule}  (from {j.start:%H:%M:%S})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
