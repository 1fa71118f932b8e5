"""The report's landing text of a dataset (rule ``report_landing``): what was run on it and its
headline table, as reStructuredText that ``workflow/report/workflow.rst`` includes (one file per
dataset of the config), so that ``snakemake --report`` opens on the results of the run rather
than on its rule graph. One file per dataset, like the dataset tables: runs of configs with other
datasets do not overwrite it.

What was run comes from the plan (``vprscale.plan.Plan.report_landing``): where the dataset
comes from and its pairs, the methods, the encoders, and every CNN model with its network, its
weights (the tables' ``weights`` column) and whether it is a random-init control. The headline is
the per-condition summary of the dataset's table (``vprscale.eval.summary``): each method
family's best row on every pair with its bootstrap interval, and the best row of the pair,
labelled with its weights.
"""

from __future__ import annotations

import csv
from pathlib import Path

from vprscale.eval.style import interval_text, metric_cell, number
from vprscale.eval.summary import FAMILIES, best_rows, labelled_row
from vprscale.io import save_text

METRIC_DEFINITIONS = {
    "auc": "area under the precision-recall curve of each query's best match, recall over all "
    "queries that have a true match (the SeqSLAM / VPR_Tutorial reading)",
    "auc_vprbench": "scikit-learn's precision_recall_curve over best-match correctness, as "
    "VPR-Bench reports it (recall relative to the correct best matches)",
    "recall_at_1": "fraction of queries with a true match whose best match is one",
}


def literal(text) -> str:
    """``text`` as an inline literal (names with ``_`` or ``*`` stay as they are)."""
    text = str(text)
    if not text:
        return ""
    if "``" in text:
        raise ValueError(f"cannot quote {text!r} as an inline literal (it holds ``)")
    return f"``{text}``"


def list_table(header: list[str], rows: list[list[str]], widths: str = "auto") -> list[str]:
    """A docutils ``list-table``; an empty cell is written as a blank item."""
    lines = [".. list-table::", "   :header-rows: 1", f"   :widths: {widths}", ""]
    for row in [header, *rows]:
        if len(row) != len(header):
            raise ValueError(f"list_table: row {row!r} has {len(row)} cells, header {len(header)}")
        for i, cell in enumerate(row):
            lines.append(("   * - " if i == 0 else "     - ") + (cell.replace("\n", " ") or " "))
    return [*lines, ""]


def section(title: str, underline: str) -> list[str]:
    return [title, underline * len(title), ""]


def role(model: dict) -> str:
    """What a model's weights are: a random-init control, trained (on a webcam archive, maybe
    after a pre-training) or pre-trained only (fractals, a downloaded caffemodel)."""
    if model["control"]:
        return "random-init control"
    return "trained" if "trained:" in model["weights"] else "pre-trained"


def what_was_run(run: dict) -> list[str]:
    d = run["dataset"]
    lines = section(f"What was run on {d['name']}", "-")
    pairs = ", ".join(f"{literal(r)} → {literal(q)}" for r, q in d["pairs"])
    lines += [
        f"Dataset {literal(d['name'])} ({d['kind']}, {d['source']}); its (reference → query) "
        f"pairs: {pairs}.",
        "",
        "Methods: " + ", ".join(map(literal, run["methods"])) + ".",
    ]
    if run.get("encoders"):
        lines += [
            "",
            "Encoders of the conv maps: " + ", ".join(map(literal, run["encoders"])) + ".",
        ]
    if run.get("sequence"):
        lines += [
            "",
            "Sequence matching (``cnn+seq``: SeqSLAM's search over a cnn row's similarity matrix) "
            "of " + ", ".join(map(literal, run["sequence"])) + ".",
        ]
    models = run.get("models", [])
    if models:
        lines += [
            "",
            "Models (the ``cnn`` rows; every table and figure labels a row with its weights: a "
            "random-init control is the same network never trained, the floor a trained network "
            "must clear):",
            "",
        ]
        rows = [
            [
                literal(m["name"]),
                m["network"],
                literal(m["weights"]),
                role(m),
                ", ".join(m["layers"]),
            ]
            for m in models
        ]
        lines += list_table(["model", "network", "weights", "role", "layers"], rows)
    ev = run.get("evaluation", {})
    if ev:
        boot = ev.get("bootstrap") or 0
        ci = f"{round(100 * float(ev.get('ci', 0.95)))}%"
        lines += [
            "",
            f"Evaluation: Recall@K for K in {ev.get('recall_ks')}; "
            + (
                f"{ci} percentile bootstrap intervals over queries ({boot} resamples)."
                if boot
                else "no bootstrap intervals (evaluation.bootstrap is 0)."
            ),
        ]
    return [*lines, ""]


def read_table(path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def headline(dataset: str, rows: list[dict], metric: str) -> list[str]:
    """The dataset's headline: per pair, the best row of each family and the best row overall."""
    best = best_rows(rows, metric)
    lines = section(f"Headline: {dataset}", "-")
    if not best:
        return [*lines, f"The table of {literal(dataset)} has no {literal(metric)} values.", ""]
    lines += [
        f"Each method family's best row on each pair, {literal(metric)} "
        f"({METRIC_DEFINITIONS[metric]}), with its bootstrap interval over queries. A family's "
        "best is the maximum over its rows (CNN: every network, layer and encoder), a summary "
        "at a glance, not a model selection; "
        "``CNN control`` is the best random-init network. The last column names the best row of "
        "the pair with its weights.",
        "",
    ]
    families = [f for f in FAMILIES if any(f in per for per in best.values())]
    table = []
    for (reference, query), per in best.items():
        top = max(per.values(), key=lambda r: number(r[metric]))
        cells = [interval_text(*metric_cell(per[f], metric)) if f in per else "" for f in families]
        table.append([f"{literal(reference)} → {literal(query)}", *cells, labelled_row(top)])
    lines += list_table(["pair", *families, "best row"], table)
    return lines


def landing_text(run: dict, rows: list[dict], metric: str = "auc") -> str:
    """The landing rst of one dataset: what was run on it, then its headline table."""
    if metric not in METRIC_DEFINITIONS:
        raise ValueError(
            f"report_landing: metric {metric!r} is not one of {', '.join(METRIC_DEFINITIONS)}"
        )
    lines = what_was_run(run) + headline(run["dataset"]["name"], rows, metric)
    return "\n".join(lines).rstrip() + "\n"


def report_landing(conf: dict, inputs: dict, output: dict) -> None:
    """Rule ``report_landing``: ``conf``: ``run`` (what was run on the dataset, from the plan)
    and ``metric``; ``inputs``: ``table`` (the dataset's ``results/tables/<dataset>.csv``);
    ``output``: ``rst``."""
    name = conf["run"]["dataset"]["name"]
    table = Path(inputs["table"])
    if table.stem != name:
        raise ValueError(
            f"report_landing: {table} is not the table of dataset {name!r} "
            f"(results/tables/{name}.csv)"
        )
    text = landing_text(conf["run"], read_table(table), conf.get("metric", "auc"))
    save_text(output["rst"], text)
