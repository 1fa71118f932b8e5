# `snakemake --report`: its guard, and the record of the last successful run that the guard's
# message names. The tables and figures it shows are declared report() outputs in eval.smk.
import shlex
import time

import yaml

from vprscale.io import save_text

# written on success; read only by check_report_inputs (for its message)
LAST_RUN = Path("results/.last_run.yaml")


# the report's landing text of a dataset: what was run and the headline table (included by
# workflow/report/workflow.rst, so that the report opens on the results)
rule report_landing:
    input:
        table="results/tables/{dataset}.csv",
    output:
        rst="results/report/{dataset}.rst",
    log:
        "results/logs/report_landing/{dataset}.log",
    params:
        conf=stage_conf("report_landing"),
    run:
        run_stage(
            "vprscale.eval.landing.report_landing",
            input,
            output,
            params,
            log,
            threads,
        )


def _relative(path):
    path, here = Path(path), Path.cwd()
    return str(path.relative_to(here) if path.is_relative_to(here) else path)


def _config_args():
    """This run's config as command-line words: --configfile FILE... --config KEY=VALUE..."""
    words = []
    if workflow.overwrite_configfiles:
        words += ["--configfile", *map(_relative, workflow.overwrite_configfiles)]
    if workflow.config_settings.config_args:
        words += ["--config", *map(str, workflow.config_settings.config_args)]
    return words


def record_last_run():
    """Note the config of this successful run in results/.last_run.yaml. Nothing that a run
    computes reads it: only check_report_inputs, to name the config in its message.
    """
    save_text(
        LAST_RUN,
        yaml.safe_dump(
            {"args": _config_args(), "datasets": list(PLAN.datasets)}, sort_keys=False
        ),
    )


def _report_file():
    """The FILE of `snakemake --report [FILE]`, or None when not making a report (or when
    --report-after-run makes it after running). The Snakefile is not told: read sys.argv.
    """
    args = sys.argv[1:]
    if "--report-after-run" in args:
        return None
    for i, arg in enumerate(args):
        if arg.startswith("--report="):
            return arg.partition("=")[2]
        if arg == "--report":
            following = args[i + 1] if i + 1 < len(args) else ""
            return (
                following
                if following and not following.startswith("-")
                else "report.html"
            )
    return None


def check_report_inputs():
    """Stop `snakemake --report` early, with a one-line message, when the report files of this
    config do not exist (Snakemake builds the report from the DAG of the config it is given, and
    a missing report file is an error): typically the results are of a run with another
    --configfile, which the message names if results/.last_run.yaml recorded it. Also when they
    exist but a dataset table holds other rows than this config makes (a run with other
    --config methods, say): the report would show that other run's table as this config's.
    """
    report_file = _report_file()
    if report_file is None:
        return
    missing = [
        f
        for f in PLAN.table_targets() + PLAN.figure_targets() + PLAN.report_targets()
        if not Path(f).exists()
    ]
    if not missing:
        others = PLAN.table_mismatches()
        if others:
            raise WorkflowError(
                f"snakemake --report: the tables on disk were not made by this config: "
                f"{'; '.join(others)}; run this config first (`snakemake --cores all "
                f"{shlex.join(_config_args())}`), then make its report"
            )
        return
    what = (
        f"snakemake --report: {len(missing)} report file(s) of this config are missing "
        f"(e.g. {missing[0]})"
    )
    here = _config_args()
    last = None
    if LAST_RUN.is_file():
        try:
            last = yaml.safe_load(LAST_RUN.read_text())["args"]
        except (OSError, yaml.YAMLError, KeyError, TypeError):
            pass
    if last is not None and last != here:
        used = shlex.join(last) if last else "the default config (no --configfile)"
        raise WorkflowError(
            f"{what}; the last successful run used {used}: make its report with "
            f"`snakemake --report {shlex.join([report_file, *last])}`, or run this config first"
        )
    raise WorkflowError(
        f"{what}: pass the --configfile of the run whose report you want "
        f"(`snakemake --report {report_file} --configfile <its config>`), or run this config first"
    )


check_report_inputs()

RUN_STARTED = time.time()


def print_run_summary():
    """The end of a run on the terminal: each pair's best row of the dataset tables this run
    wrote (none when it wrote none), and where the tables, figures and report are."""
    from vprscale.eval.summary import terminal_summary

    tables = [
        p
        for p in (Path(f"results/tables/{d}.csv") for d in PLAN.datasets)
        if p.is_file() and p.stat().st_mtime >= RUN_STARTED
    ]
    if not tables:
        return
    command = shlex.join(
        ["snakemake", "--report", "results/report.html", *_config_args()]
    )
    print(
        "\nSummary: each pair's best row, its weights, auc [95% interval] "
        "(results/tables/summary/ has every family's best row):\n"
        + terminal_summary(tables)
        + "\nTables: results/tables/ (auc.csv, <dataset>.csv/.md, layers/, summary/); "
        "figures: results/figures/\n"
        f"Report (one HTML file, opens on what was run and the headline tables): {command}",
        file=sys.stderr,
    )


onsuccess:
    record_last_run()
    print_run_summary()
