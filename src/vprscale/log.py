"""One package logger with one format (STYLE 13).

A workflow job logs INFO and up to the terminal and DEBUG and up to its rule's log file. When a
job fails, the terminal gets one line (the error and the log file's path) and the log file gets
the full traceback, once.
"""

from __future__ import annotations

import inspect
import logging
import os
import sys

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


def setup_logging(log_file: str | None = None, level: int = logging.INFO) -> logging.Logger:
    """Route the package logger to stderr (``level`` and up, no tracebacks) and, when given,
    to ``log_file`` (a rule's ``log:``; DEBUG and up, with tracebacks)."""
    for handler in list(logger.handlers):
        logger.removeHandler(handler)
        handler.close()
    terminal = logging.StreamHandler(sys.stderr)
    terminal.setLevel(level)
    terminal.setFormatter(_NoTracebackFormatter(FORMAT, datefmt=DATEFMT))
    logger.addHandler(terminal)
    if log_file:
        file_handler = logging.FileHandler(log_file, mode="w")
        file_handler.setLevel(logging.DEBUG)
        file_handler.setFormatter(logging.Formatter(FORMAT, datefmt=DATEFMT))
        logger.addHandler(file_handler)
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
    log.debug(
        "%s(%s)",
        name,
        ", ".join([*map(repr, args), *(f"{k}={v!r}" for k, v in kwargs.items())]),
    )
    try:
        return func(*args, **kwargs)
    except Exception as err:
        if not log_file:
            raise
        log.error("%s failed: %s  (traceback: %s)", name, _describe(err), log_file, exc_info=True)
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


def run_rule(smk, stage):
    """What every ``workflow/scripts/<rule>.py`` does: ``stage(conf, inputs, output[, threads])``
    under :func:`run_logged`, with the rule's log.

    ``conf`` is the rule's ``params.conf`` (its stage's conf, resolved once by
    :func:`vprscale.plan.resolve` when the DAG is built; ``{}`` when it has none), ``inputs`` the
    dict of its named inputs, ``output`` its outputs as :func:`rule_files` gives them, and
    ``threads`` the rule's ``threads:`` for a stage that takes them. A script reads nothing else
    (never ``snakemake.config``), so that what a job depends on is exactly what it is given.
    """
    params = dict(smk.params.items())
    conf = params.get("conf", {})
    inputs = {k: _files(v) for k, v in smk.input.items()}
    kwargs = {"threads": smk.threads} if "threads" in inspect.signature(stage).parameters else {}
    return run_logged(smk.log[0], stage, conf, inputs, rule_files(smk.output), **kwargs)
