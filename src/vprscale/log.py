"""One package logger with one format (STYLE 13), and the two ways a workflow job runs a stage.

A workflow job logs INFO and up to the terminal and DEBUG and up to its rule's log file. When a
job fails, the terminal gets one line (the error and the log file's path) and the log file gets
the full traceback, once.

A rule runs its stage either in a process of its own (``script: ../scripts/<rule>.py``, whose one
line is :func:`run_rule`) or in a thread of the Snakemake process itself (``run:`` calling
:func:`run_stage`; the workflow profile sets ``force-use-threads``). The second skips an
interpreter start and the imports (numpy, h5py, scipy, matplotlib: 0.5 to 1.5 s a job), which
dominate the small evaluation, encoding and matching jobs. Several such jobs share the process, so
:func:`run_stage` routes each record to the log file of the job whose thread wrote it (threads a
stage starts through :func:`job_threads` count as the job's), gives each job's threads its
rule's BLAS and OpenMP thread count (:func:`limit_threads`), and a stage run this way must not
change process-wide state (global RNGs, pyplot, warnings filters, BLAS thread limits,
``os.environ``): the rules whose stages do (training, weight initialisation, the BoW
verification, the downloads and the generators that fork) keep their scripts. The torch stages
that run in-process (extraction, the network and heat-map figures) set torch's thread count to
their rule's threads, 2 for all of them.
"""

from __future__ import annotations

import ctypes
import importlib
import inspect
import logging
import os
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

LOGGER_NAME = "vprscale"
FORMAT = "[%(asctime)s %(levelname)s %(name)s] %(message)s"
DATEFMT = "%H:%M:%S"

logger = logging.getLogger(LOGGER_NAME)


class _NoTracebackFormatter(logging.Formatter):
    """Format a record without its traceback (the terminal's one-line view of an error)."""

    def format(self, record: logging.LogRecord) -> str:
        if not (record.exc_info or record.exc_text or record.stack_info):
            return super().format(record)
        bare = logging.makeLogRecord(record.__dict__)
        bare.exc_info = bare.exc_text = bare.stack_info = None
        return super().format(bare)


def _detach_handlers() -> None:
    for handler in list(logger.handlers):
        logger.removeHandler(handler)
        handler.close()


def _terminal_handler(level: int) -> logging.Handler:
    """stderr, ``level`` and up, without tracebacks."""
    terminal = logging.StreamHandler(sys.stderr)
    terminal.setLevel(level)
    terminal.setFormatter(_NoTracebackFormatter(FORMAT, datefmt=DATEFMT))
    return terminal


def _file_handler(log_file: str) -> logging.Handler:
    """A rule's log file, DEBUG and up, with tracebacks."""
    handler = logging.FileHandler(log_file, mode="w")
    handler.setLevel(logging.DEBUG)
    handler.setFormatter(logging.Formatter(FORMAT, datefmt=DATEFMT))
    return handler


def _call_line(name: str, args, kwargs) -> str:
    """``stage(arg, ..., key=value)``: the call a job logs at DEBUG (its log file only)."""
    return (
        f"{name}(" + ", ".join([*map(repr, args), *(f"{k}={v!r}" for k, v in kwargs.items())]) + ")"
    )


def _failure_line(name: str, err: BaseException, log_file: str) -> str:
    """The one terminal line of a failed stage."""
    return f"{name} failed: {_describe(err)}  (traceback: {log_file})"


def setup_logging(log_file: str | None = None, level: int = logging.INFO) -> logging.Logger:
    """Route the package logger to stderr (``level`` and up, no tracebacks) and, when given,
    to ``log_file`` (a rule's ``log:``; DEBUG and up, with tracebacks)."""
    _detach_handlers()
    logger.addHandler(_terminal_handler(level))
    if log_file:
        logger.addHandler(_file_handler(log_file))
    logger.setLevel(min(level, logging.DEBUG) if log_file else level)
    logger.propagate = False
    return logger


def _describe(err: BaseException) -> str:
    text = str(err).strip()
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def run_logged(log_file: str | None, func, *args, **kwargs):
    """Call ``func`` with the package logger routed to ``log_file`` (what workflow scripts use).

    The call and its arguments are logged at DEBUG (log file only). If ``func`` raises and
    ``log_file`` is given, the traceback goes to the log file only, the terminal gets one line
    naming the error and the log file, and the process exits with status 1 through
    ``SystemExit`` (so no second traceback is printed). Without ``log_file`` (a library caller
    or a test) the original exception propagates unchanged.
    """
    name = getattr(func, "__qualname__", repr(func))
    log = setup_logging(log_file)
    log.debug("%s", _call_line(name, args, kwargs))
    try:
        return func(*args, **kwargs)
    except Exception as err:
        if not log_file:
            raise
        log.error("%s", _failure_line(name, err, log_file), exc_info=True)
        raise SystemExit(1) from None


def _files(value):
    """A Snakemake input/output entry as plain strings: ``str`` or ``list[str]``."""
    return str(value) if isinstance(value, str | os.PathLike) else [str(v) for v in value]


def rule_files(files) -> str | list[str] | dict[str, str | list[str]]:
    """A rule's ``output`` (or ``input``) as a stage receives it: the dict of its names when it
    has names, else its one file as ``str``, else the list of its files."""
    named = dict(files.items())
    if named:
        return {k: _files(v) for k, v in named.items()}
    files = [str(f) for f in files]
    return files[0] if len(files) == 1 else files


def _stage_args(stage, params, input, output, threads) -> tuple[tuple, dict]:
    params = dict(params.items())
    conf = params.get("conf", {})
    inputs = {k: _files(v) for k, v in input.items()}
    kwargs = {"threads": threads} if "threads" in inspect.signature(stage).parameters else {}
    return (conf, inputs, rule_files(output)), kwargs


def run_rule(smk, stage):
    """What every ``workflow/scripts/<rule>.py`` does: ``stage(conf, inputs, output[, threads])``
    under :func:`run_logged`, with the rule's log.

    ``conf`` is the rule's ``params.conf`` (its stage's conf, resolved once by
    :func:`vprscale.plan.resolve` when the DAG is built; ``{}`` when it has none), ``inputs`` the
    dict of its named inputs, ``output`` its outputs as :func:`rule_files` gives them, and
    ``threads`` the rule's ``threads:`` for a stage that takes them. A script reads nothing else
    (never ``snakemake.config``), so that what a job depends on is exactly what it is given.
    """
    args, kwargs = _stage_args(stage, smk.params, smk.input, smk.output, smk.threads)
    return run_logged(smk.log[0], stage, *args, **kwargs)


# --------------------------------------------------------------------------------------------
# stages run in a thread of the Snakemake process (rules with ``run: run_stage(...)``)

# in a job's threads: .handler, its log file's handler; .threads, its rule's threads
_job = threading.local()


class StageFailed(Exception):
    """A stage run by :func:`run_stage` failed; its traceback is in the job's log file."""


class _JobLogRouter(logging.Handler):
    """Hands each record to the log file handler of the job whose thread emitted it."""

    def emit(self, record: logging.LogRecord) -> None:
        handler = getattr(_job, "handler", None)
        if handler is not None and record.levelno >= handler.level:
            handler.handle(record)


_setup_lock = threading.Lock()


def _in_process_logging() -> None:
    """Once per process: the terminal handler (INFO, no tracebacks) and the job router."""
    with _setup_lock:
        if any(isinstance(h, _JobLogRouter) for h in logger.handlers):
            return
        _detach_handlers()
        logger.addHandler(_terminal_handler(logging.INFO))
        logger.addHandler(_JobLogRouter())
        logger.setLevel(logging.DEBUG)
        logger.propagate = False


def _adopt(handler: logging.Handler | None, threads: int | None) -> None:
    _job.handler = handler
    _job.threads = threads
    if threads is not None:
        limit_threads(threads)


def limit_threads(threads: int) -> None:
    """Give the calling thread the BLAS and OpenMP thread count ``threads``, as a job process
    with ``OMP_NUM_THREADS=OPENBLAS_NUM_THREADS=threads`` has: numpy's and scipy's OpenBLAS
    through ``openblas_set_num_threads_local``, every loaded OpenMP runtime (faiss's, and the
    OpenBLAS that faiss brings, which runs on it) through ``omp_set_num_threads``; both are
    per-thread settings, so jobs beside this one keep theirs. A BLAS product can round
    differently with another thread count (it splits its sums otherwise), so an in-process
    stage computes bit for bit what its process did."""
    from threadpoolctl import threadpool_info

    for lib in threadpool_info():
        handle = _native(lib["filepath"])
        if lib["internal_api"] == "openblas":
            setter = getattr(handle, "openblas_set_num_threads_local", None)
        elif lib["internal_api"] == "openmp":
            setter = getattr(handle, "omp_set_num_threads", None)
        else:
            setter = None
        if setter is not None:
            setter(ctypes.c_int(max(1, int(threads))))


_natives: dict[str, ctypes.CDLL] = {}
# the modules whose native BLAS / OpenMP runtimes the stages use: loaded before a job's limits
# are set (limit_threads reaches only loaded libraries; one loaded later by the stage itself
# would run at its default thread count, not the job's)
_RUNTIMES = ("faiss", "scipy.linalg")


def _load_runtimes() -> None:
    for module in _RUNTIMES:
        if module not in sys.modules:
            importlib.import_module(module)


def _native(path: str) -> ctypes.CDLL:
    if path not in _natives:
        _natives[path] = ctypes.CDLL(path)
    return _natives[path]


def job_threads(max_workers: int) -> ThreadPoolExecutor:
    """A thread pool whose threads log into the log file of the job that made it (every stage's
    own pool is made here, so that what its workers log is not lost when it runs in-process)."""
    return ThreadPoolExecutor(
        max_workers=max(1, max_workers),
        initializer=_adopt,
        initargs=(getattr(_job, "handler", None), getattr(_job, "threads", None)),
    )


def stage_function(target: str):
    """``"package.module.function"`` -> the function (imported on first use)."""
    module, _, name = target.rpartition(".")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as err:
        raise ImportError(f"stage {target!r}: no function {name!r} in module {module!r}") from err


def run_stage(target: str, input, output, params, log, threads: int = 1):
    """What a ``run:`` rule does: the stage ``target`` (``"module.function"``) called as
    :func:`run_rule` calls it, in this thread of the Snakemake process.

    Its records go to the rule's log file (DEBUG and up, with tracebacks) and INFO and up to the
    terminal, as in a script job. If the stage raises, the traceback goes to the log file only,
    the terminal gets one line naming the error and the log file, and :class:`StageFailed`
    (whose message is that line) fails the job.
    """
    stage = stage_function(target)
    args, kwargs = _stage_args(stage, params, input, output, threads)
    log_file = str(log[0])
    _in_process_logging()
    _load_runtimes()
    handler = _file_handler(log_file)
    previous = getattr(_job, "handler", None), getattr(_job, "threads", None)
    name = getattr(stage, "__qualname__", target)
    try:
        _adopt(handler, threads)
        logger.debug("%s", _call_line(name, args, kwargs))
        try:
            return stage(*args, **kwargs)
        except Exception as err:
            line = _failure_line(name, err, log_file)
            logger.error("%s", line, exc_info=True)
            raise StageFailed(line) from None
    finally:
        _job.handler, _job.threads = previous
        handler.close()
