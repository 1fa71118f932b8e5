"""One fix to Snakemake's scheduler, applied by ``workflow/Snakefile`` before any job runs.

Snakemake 9's job rate limiter (``--max-jobs-per-timespan``, default 100 jobs per 1 s) ends
every scheduler pass by starting a ``threading.Timer`` that wakes the scheduler for another pass
after the timespan (``JobScheduler._schedule_reevalutation``, sic). That pass starts another
timer, and so on: every pass that a finished job triggers starts a chain of one pass a second
that lasts the whole run. By job 362 of the default run's 438 the Snakemake process ran ~230
passes a second, each re-sizing every ready job's input files and running the job selector, on
a new thread each (py-spy counted 135,000 timer threads), in the very process whose threads run
vprscale's in-process jobs (``vprscale.log.run_stage``): 30-50% of a core taken from them.
Upstream: snakemake/snakemake#3744 (the extra wake-ups) and #3804 (a run "fork-bombing itself").

:func:`quiet_reevaluation` keeps what the timer is for (a pass after the timespan, when the rate
limit or a queue input made the scheduler wait) and drops the chains: at most one re-evaluation
is pending at a time, and its timer is a daemon thread, so it never holds up the end of a run.
Jobs are selected exactly as before; only passes that would find nothing new are skipped.
"""

from __future__ import annotations

import threading
from typing import Any

_LOCK = threading.Lock()
_PENDING = "_vprscale_reevaluation"


def _schedule_one_reevaluation(self: Any, delay: float) -> None:
    """A pass of the scheduler ``delay`` seconds from now, unless one is pending already (it
    comes no later, and a pass re-evaluates every job)."""
    with _LOCK:
        if getattr(self, _PENDING, None) is not None:
            return

        def fire() -> None:
            with _LOCK:  # no longer pending before the pass it wakes can ask for the next one
                setattr(self, _PENDING, None)
            self._open_jobs.release()

        timer = threading.Timer(delay, fire)
        timer.daemon = True
        setattr(self, _PENDING, timer)
        timer.start()


def quiet_reevaluation() -> bool:
    """Install :func:`_schedule_one_reevaluation` on Snakemake's ``JobScheduler``; returns
    whether it did (False, with nothing changed, on a Snakemake without that method)."""
    try:
        from snakemake.scheduling.job_scheduler import JobScheduler
    except ImportError:  # another layout of Snakemake: leave it as it is
        return False
    if not hasattr(JobScheduler, "_schedule_reevalutation"):
        return False
    JobScheduler._schedule_reevalutation = _schedule_one_reevaluation
    return True
