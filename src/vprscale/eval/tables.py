"""AUC tables: evaluation records -> one table per dataset -> ``results/tables/auc.csv``.

Two steps, so that runs of different configs add up rather than overwrite each other:

1. :func:`dataset_table` (rule ``dataset_table``) writes ``results/tables/{dataset}.csv`` (and
   the same rows as ``{dataset}.md`` and ``{dataset}.html``) from that dataset's evaluation
   records (``results/evaluation/{dataset}/{reference}/{query}/{method}.json``).
2. :func:`auc_table` (rule ``auc_table``) merges dataset tables into ``results/tables/auc.csv``
   (:func:`merge_tables`). The workflow passes every dataset table in ``results/tables/``: the
   current config's, and those that runs of other configs left there.

:func:`encoder_table` (rule ``encoder_table``) compares the encoders of one dataset table.

Each table has one row per key (dataset, reference, query, method, model, network, layer,
encoder, weights); ``model`` is the name of the model in the config's ``models`` section, so two
models of one network and one kind of weights (the random-init controls of several seeds, say)
are two rows; ``model``/``network``/``layer``/``encoder``/``weights`` are empty for methods
without a network.
The columns are :func:`table_columns`: the key, both AUC definitions, one ``recall_at_<K>`` column
per K of ``evaluation.recall_ks`` (``recall_at_1`` always), ``recall_at_100p``, the bootstrap
interval bounds of ``auc``, ``auc_vprbench`` and ``recall_at_1`` (``auc_ci_low``, ``auc_ci_high``,
``auc_vprbench_ci_low``, ``auc_vprbench_ci_high``, ``recall_at_1_ci_low``,
``recall_at_1_ci_high``), ``n_queries``, ``n_queries_with_match`` and ``ground_truth``. In the
merged table the K's are the union of the merged tables' K's, blank where a table lacks one; the
interval bounds are blank where the bootstrap was off (``evaluation.bootstrap: 0``) and in tables
written before they existed. Both AUC definitions are reported (see :mod:`vprscale.eval.metrics`):

- ``auc``: recall over all queries that have a true match (SeqSLAM; VPR_Tutorial's
  ``createPR(..., matching='single')`` at every distinct score);
- ``auc_vprbench``: scikit-learn's precision_recall_curve over best-match correctness (VPR-Bench).

The Markdown and HTML tables show each interval in its metric's cell, ``0.412 [0.371, 0.455]``.
"""

from __future__ import annotations

import csv
import html
import json
import re
from collections.abc import Iterable
from pathlib import Path

from vprscale.eval.figures import encoder_figure
from vprscale.io import atomic_path, save_text
from vprscale.log import logger

KEY = ["dataset", "reference", "query", "method", "model", "network", "layer", "encoder", "weights"]
LABELS = ["model", "network", "layer", "encoder", "weights"]  # empty for methods without a network
# key columns a table written by an earlier version may lack: read as blank (its rows were
# unique without them)
OPTIONAL_KEY = ("model",)
CI_METRICS = ["auc", "auc_vprbench", "recall_at_1"]  # the metrics with a bootstrap interval
CI_COLUMNS = [f"{m}_ci_{end}" for m in CI_METRICS for end in ("low", "high")]
_CI_SETTINGS = ("ci_level", "bootstrap_resamples")  # in the records; the captions state them
_HEAD = [*KEY, "auc", "auc_vprbench"]
_TAIL = [
    "recall_at_100p",
    *CI_COLUMNS,
    "n_queries",
    "n_queries_with_match",
    "ground_truth",
]
_RECALL_AT_K = re.compile(r"recall_at_(\d+)")

AUC_CAPTION = (
    "`auc`: area under the precision-recall curve of each query's best match, thresholded on its "
    "score, with recall over all queries that have a true match (SeqSLAM; VPR_Tutorial's "
    "`createPR` with `matching='single'` evaluated at every distinct score, not its demo's "
    "`matching='multi'`). "
    "`auc_vprbench`: scikit-learn's precision_recall_curve over best-match correctness "
    "(VPR-Bench; recall is relative to the correct best matches, so it is usually much higher). "
    "R@K: fraction of the queries with a true match that have one among their K best references "
    "(equal similarities ranked lowest reference index first); its denominator is the number of "
    "queries with a true match, not all queries as in VPR-Bench's R@K. "
    "R@100P: recall at 100% precision."
)
WITH_MATCH_CAPTION = (
    "`with match`: queries that have a true match (the denominator of `auc` and R@K); shown "
    "because it differs from `queries` in some rows."
)
SOFT_CAPTION = (
    "With a soft band, references inside it but outside the hard tolerance are ignored: removed "
    "from each query's ranking before its best match is chosen, so they count neither as correct "
    "nor as wrong."
)


def recall_column(k: int) -> str:
    return f"recall_at_{k}"


def table_columns(recall_ks: Iterable[int]) -> list[str]:
    """The columns of a table with Recall@K for ``recall_ks`` (``recall_at_1`` always, sorted)."""
    ks = sorted({1, *map(int, recall_ks)})
    return _HEAD + [recall_column(k) for k in ks] + _TAIL


def recall_ks_of(columns: Iterable[str]) -> list[int]:
    """The K's of the ``recall_at_<K>`` columns among ``columns`` (not ``recall_at_100p``)."""
    return sorted(int(m.group(1)) for c in columns if (m := _RECALL_AT_K.fullmatch(c)))


def _fmt(value) -> str:
    return f"{value:.4f}" if isinstance(value, float) else str(value)


def _f3(value) -> str:
    if isinstance(value, float):
        return f"{value:.3f}"
    return str(value) if value != "" else "-"


def _key(row: dict) -> tuple[str, ...]:
    return tuple(str(row[c]) for c in KEY)


def _describe(key: tuple[str, ...], columns: list[str] = KEY) -> str:
    return ", ".join(f"{c}={v!r}" for c, v in zip(columns, key, strict=True) if v != "")


def _write_csv(path: str | Path, columns: list[str], rows: list[dict]) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({c: _fmt(row.get(c, "")) for c in columns})


def rows_file(table: str | Path) -> Path:
    """Where the keys of a table's rows are kept between runs: ``.<stem>.rows.json`` beside it
    (a dot file, so no table merge reads it; Snakemake deletes a job's outputs before it runs,
    so the table itself is gone when the job that replaces it starts)."""
    table = Path(table)
    return table.with_name(f".{table.stem}.rows.json")


def report_dropped_rows(table: str | Path, rows: list[dict], why: str) -> list[tuple[str, ...]]:
    """Say, as a warning, which rows of the previous ``table`` the new ``rows`` no longer have
    and ``why``; then keep the new rows' keys for the next run. Returns the dropped keys.

    Runs of other configs add up in ``auc.csv`` only through their dataset tables: a dataset
    rerun with fewer methods or models replaces its table, and its earlier rows leave it. That
    is the behaviour (a table holds what its dataset's last run made); no row leaves silently.
    """
    keep = rows_file(table)
    before: list[tuple[str, ...]] = []
    if keep.is_file():
        try:
            before = [tuple(k) for k in json.loads(keep.read_text())]
        except (OSError, ValueError, TypeError):
            before = []
    now = {_key(r) for r in rows}
    columns = KEY
    if before and all(len(k) == len(KEY) - len(OPTIONAL_KEY) for k in before):
        # kept by a version whose key had no model column: compare on the columns it had
        columns = [c for c in KEY if c not in OPTIONAL_KEY]
        at = [KEY.index(c) for c in columns]
        dropped = [k for k in before if k not in {tuple(n[i] for i in at) for n in now}]
    else:
        dropped = [k for k in before if k not in now]
    if dropped:
        listed = "; ".join(_describe(k, columns) for k in dropped[:10])
        more = f"; and {len(dropped) - 10} more" if len(dropped) > 10 else ""
        logger.warning(
            "%d row(s) of the previous %s are not in it any more (%s): %s%s",
            len(dropped),
            table,
            why,
            listed,
            more,
        )
    save_text(keep, json.dumps(sorted(now)))
    return dropped


def dataset_rows(records: list[str | Path], dataset: str, recall_ks: Iterable[int]) -> list[dict]:
    """Rows of one dataset's table from its evaluation records (JSON files), sorted by key.

    Raises ``ValueError`` naming the file when a record belongs to another dataset, lacks a
    requested ``recall_at_<K>``, or repeats another record's key. ``recall_at_1`` is always a
    column; it is blank if ``recall_ks`` did not ask for it.
    """
    columns = table_columns(recall_ks)
    required = {recall_column(int(k)) for k in recall_ks}
    rows: list[dict] = []
    seen: dict[tuple[str, ...], Path] = {}
    for path in map(Path, records):
        with open(path) as fh:
            rec = json.load(fh)
        if rec.get("dataset") != dataset:
            raise ValueError(
                f"{path}: evaluation record of dataset {rec.get('dataset')!r} in the table of "
                f"{dataset!r}"
            )
        missing = sorted(required - set(rec))
        if missing:
            raise ValueError(
                f"{path}: no {', '.join(missing)} (evaluation.recall_ks asks for it): rerun its "
                "evaluation"
            )
        row = {c: "" if rec.get(c) is None else rec[c] for c in columns}
        row.update({c: rec.get(c) or "" for c in LABELS})
        # the bootstrap's settings, for the caption (not table columns)
        row.update({c: rec[c] for c in _CI_SETTINGS if c in rec})
        key = _key(row)
        if key in seen:
            raise ValueError(
                f"{path}: a second record for {_describe(key)} (the first is {seen[key]})"
            )
        seen[key] = path
        rows.append(row)
    rows.sort(key=_key)
    return rows


def dataset_table(conf: dict, inputs: dict, output: dict) -> list[dict]:
    """Rule ``dataset_table``: one dataset's table as CSV, Markdown and HTML from its records.

    Args:
        conf: ``dataset``, the dataset's name; ``recall_ks``, the config's
            ``evaluation.recall_ks`` (the table's ``recall_at_<K>`` columns, and 1).
        inputs: ``records``, the dataset's evaluation records (``.json``).
        output: ``table`` (``.csv``), ``markdown`` (``.md``) and ``html`` (``.html``).
    """
    dataset, recall_ks = conf["dataset"], list(conf["recall_ks"])
    rows = dataset_rows(list(inputs["records"]), dataset, recall_ks)
    _write_csv(output["table"], table_columns(recall_ks), rows)
    why = "this run's config does not make them: its methods, models, layers or encoders differ"
    report_dropped_rows(output["table"], rows, why)
    save_text(output["markdown"], markdown_table(dataset, rows, recall_ks))
    save_text(output["html"], html_table(dataset, rows, recall_ks))
    logger.info("wrote %d rows of %s to %s (and .md, .html)", len(rows), dataset, output["table"])
    return rows


def read_table(path: str | Path) -> tuple[list[str], list[dict]]:
    """A dataset table CSV: its columns and rows (as strings); checks the key columns exist."""
    path = Path(path)
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        columns = list(reader.fieldnames or [])
        rows = []
        for row in reader:
            if None in row:
                raise ValueError(f"{path}: line {reader.line_num} has more fields than the header")
            rows.append({c: "" if v is None else v for c, v in row.items()})
    for c in OPTIONAL_KEY:
        if c not in columns:
            columns.insert(KEY.index(c), c)
            for row in rows:
                row[c] = ""
    missing = [c for c in KEY if c not in columns]
    if missing:
        raise ValueError(f"{path}: not a dataset table, no column(s) {', '.join(missing)}")
    return columns, rows


def merge_tables(tables: list[str | Path], output: str | Path) -> list[dict]:
    """Merge dataset tables (``{dataset}.csv``) into one table, one row per key.

    Each file's ``dataset`` column must equal its file name (``nordland.csv`` holds ``nordland``
    rows only) and no key may appear twice; otherwise ``ValueError`` names the file. The columns
    are :func:`table_columns` of the union of the tables' K's (blank where a table lacks one),
    then any other columns of the inputs in the order first seen.
    """
    rows: list[dict] = []
    seen: dict[tuple[str, ...], Path] = {}
    ks: set[int] = set()
    extra: list[str] = []
    for path in map(Path, tables):
        columns, table_rows = read_table(path)
        ks.update(recall_ks_of(columns))
        for row in table_rows:
            if row["dataset"] != path.stem:
                raise ValueError(
                    f"{path}: a row of dataset {row['dataset']!r}, but a dataset table holds "
                    f"only the dataset of its file name ({path.stem!r})"
                )
            key = _key(row)
            if key in seen:
                where = "earlier in it" if seen[key] == path else f"also in {seen[key]}"
                raise ValueError(f"{path}: a second row for {_describe(key)} ({where})")
            seen[key] = path
            rows.append(row)
        extra += [c for c in columns if c not in extra]
    merged_columns = table_columns(ks)
    merged_columns += [c for c in extra if c not in merged_columns]
    rows.sort(key=_key)
    _write_csv(output, merged_columns, rows)
    logger.info("merged %d rows of %d table(s) into %s", len(rows), len(tables), output)
    return rows


def auc_table(conf: dict, inputs: dict, output: str) -> list[dict]:
    """Rule ``auc_table``: :func:`merge_tables` of the dataset tables into ``auc.csv``.

    Args:
        conf: none (``{}``).
        inputs: ``tables``, the dataset tables (``results/tables/{dataset}.csv``).
        output: the merged table (``results/tables/auc.csv``).
    """
    rows = merge_tables(list(inputs["tables"]), output)
    why = "their dataset table lost them, or was deleted from results/tables/"
    report_dropped_rows(output, rows, why)
    return rows


# ---- Markdown and HTML renderings of one dataset's table ---------------------------------------
def _display(dataset: str, rows: list[dict], recall_ks: Iterable[int]):
    """Title, caption, headers and cells shared by the Markdown and HTML renderings."""
    ks = sorted({1, *map(int, recall_ks)})
    columns = {  # table column -> displayed header
        "reference": "reference",
        "query": "query",
        "method": "method",
        "model": "model",
        "network": "network",
        "layer": "layer",
        "encoder": "encoder",
        "weights": "weights",
        "auc": "auc",
        "auc_vprbench": "auc_vprbench",
        **{recall_column(k): f"R@{k}" for k in ks},
        "recall_at_100p": "R@100P",
        "n_queries": "queries",
    }
    caption = AUC_CAPTION
    if any(str(r["n_queries_with_match"]) != str(r["n_queries"]) for r in rows):
        columns["n_queries_with_match"] = "with match"
        caption += " " + WITH_MATCH_CAPTION
    if any(_has_ci(r, m) for r in rows for m in CI_METRICS):
        caption += " " + _ci_caption(rows)
    gts = sorted({str(r["ground_truth"]) for r in rows if r["ground_truth"] != ""})
    if gts:
        caption = f"Ground truth: {'; '.join(gts)}. {caption}"
        if any("soft" in g for g in gts):
            caption += " " + SOFT_CAPTION
    cells = [[_cell(r, c) for c in columns] for r in rows]
    return f"{dataset}: AUC per method", caption, list(columns.values()), cells


def _has_ci(row: dict, metric: str) -> bool:
    return all(row.get(c) not in (None, "") for c in (f"{metric}_ci_low", f"{metric}_ci_high"))


def _cell(row: dict, column: str, with_ci: Iterable[str] = CI_METRICS) -> str:
    """A displayed cell: the value, and ``[low, high]`` after a column of ``with_ci`` that has an
    interval (``<column>_ci_low`` and ``<column>_ci_high``)."""
    text = _f3(row.get(column, ""))
    if column in with_ci and _has_ci(row, column):
        text += f" [{_f3(row[f'{column}_ci_low'])}, {_f3(row[f'{column}_ci_high'])}]"
    return text


def _ci_caption(rows: list[dict]) -> str:
    """What the brackets are, with the levels and resample counts of the rows that have them."""
    shown = [r for r in rows if any(_has_ci(r, m) for m in CI_METRICS)]
    levels = sorted({float(r["ci_level"]) for r in shown if r.get("ci_level") not in (None, "")})
    counts = sorted({int(r["bootstrap_resamples"]) for r in shown if r.get("bootstrap_resamples")})
    level = " or ".join(f"{100 * v:g}%" for v in levels) or "a"
    resamples = " or ".join(map(str, counts)) if counts else "B"
    return (
        f"[low, high] after `auc`, `auc_vprbench` and R@1: {level} percentile bootstrap interval "
        f"over queries ({resamples} resamples of the queries with replacement; references and "
        "matches fixed)."
    )


def markdown_table(dataset: str, rows: list[dict], recall_ks: Iterable[int] = (1, 5, 10)) -> str:
    """A Markdown AUC table for one dataset, with a caption stating both AUC definitions.

    Shows a ``with match`` column (``n_queries_with_match``) only when it differs from
    ``n_queries`` in some row, and a row's bootstrap intervals in its ``auc``, ``auc_vprbench``
    and R@1 cells (``0.412 [0.371, 0.455]``; the caption states the level and resamples).
    """
    title, caption, headers, cells = _display(dataset, rows, recall_ks)
    lines = [
        f"# {title}",
        "",
        caption,
        "",
        "| " + " | ".join(headers) + " |",
        "|" + "|".join(["---"] * len(headers)) + "|",
    ]
    lines += ["| " + " | ".join(row) + " |" for row in cells]
    return "\n".join(lines) + "\n"


def _inline(text: str) -> str:
    return re.sub(r"`([^`]+)`", r"<code>\1</code>", html.escape(text, quote=False))


def html_table(dataset: str, rows: list[dict], recall_ks: Iterable[int] = (1, 5, 10)) -> str:
    """The Markdown table as a standalone HTML page (what ``snakemake --report`` can display)."""
    title, caption, headers, cells = _display(dataset, rows, recall_ks)
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "\n".join(
        "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in cells
    )
    return (
        "<!DOCTYPE html>\n<html><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title>\n<style>"
        "body{font-family:sans-serif;font-size:14px;margin:1em}"
        "table{border-collapse:collapse}th,td{border:1px solid #ccc;padding:2px 6px}"
        "td{font-variant-numeric:tabular-nums}th{background:#eee}"
        "</style></head><body>\n"
        f"<h1>{html.escape(title)}</h1>\n<p>{_inline(caption)}</p>\n"
        f"<table>\n<thead><tr>{head}</tr></thead>\n<tbody>\n{body}\n</tbody>\n</table>\n"
        "</body></html>\n"
    )


# ---- the encoder comparison (the paper's Figure 5) ---------------------------------------------
ENCODER_COLUMNS = ["dataset", "reference", "query", "model", "network", "weights", "layer"]


def _conv_index(layer: str) -> int:
    m = re.fullmatch(r"conv(\d+)", layer)
    return int(m.group(1)) if m else -1


def encoder_comparison(
    rows: list[dict], metric: str = "auc", order: list[str] | None = None
) -> tuple[list[str], list[dict]]:
    """The encoders side by side on each network's last conv layer, per pair and network.

    ``rows`` are a dataset table's (strings or numbers). For every (reference, query, model,
    network, weights) of the ``cnn`` rows, the last conv layer L is the highest ``convN`` with
    encoder ``none`` (conv6 for AMOSNet/HybridNet, conv5 for CaffeNet/PlaceNet); each encoder's
    value is its row at layer L, or for a multi-layer label (``conv5+conv6``) the row whose
    label ends in L. Returns the encoder names (``none`` first, then in order of appearance) and
    one row per group with ``metric`` per encoder ("" where an encoder has no row there).
    ``order`` puts those encoders first (the config's order).
    """
    groups: dict[tuple, dict] = {}
    encoders: list[str] = list(dict.fromkeys(["none", *(order or [])]))
    for r in rows:
        if r["method"] != "cnn":
            continue
        key = (
            r["dataset"],
            r["reference"],
            r["query"],
            r.get("model", ""),
            r["network"],
            r["weights"],
        )
        groups.setdefault(key, {})[(r["layer"], r["encoder"])] = r
        if r["encoder"] not in encoders:
            encoders.append(r["encoder"])
    out = []
    for key, by_row in groups.items():
        convs = [layer for layer, enc in by_row if enc == "none" and _conv_index(layer) > 0]
        if not convs:
            continue
        last = max(convs, key=_conv_index)
        row = dict(zip(ENCODER_COLUMNS, [*key, last], strict=True))
        for enc in encoders:
            hits = [
                r
                for (layer, e), r in by_row.items()
                if e == enc and (layer == last or layer.split("+")[-1] == last)
            ]
            row[enc] = _number(hits[0][metric]) if hits else ""
            for end in ("low", "high"):  # the row's bootstrap interval, where the table has one
                value = hits[0].get(f"{metric}_ci_{end}", "") if hits else ""
                row[f"{enc}_ci_{end}"] = _number(value) if value not in (None, "") else ""
        out.append(row)
    out.sort(key=lambda r: tuple(str(r[c]) for c in ENCODER_COLUMNS))
    return encoders, out


def _number(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return value


def encoder_table(conf: dict, inputs: dict, output: dict) -> list[dict]:
    """Rule ``encoder_table``: the encoder comparison of one dataset table (CSV, Markdown and a
    bar figure, :func:`vprscale.eval.figures.encoder_figure`).

    Args:
        conf: ``dataset``, the dataset's name; ``order``, the config's encoder names (shown
            first, in this order, after ``none``).
        inputs: ``table``, the dataset's table (``results/tables/{dataset}.csv``).
        output: ``table`` (``.csv``), ``markdown`` (``.md``) and ``figure`` (``.png``).
    """
    dataset = conf["dataset"]
    _, rows = read_table(inputs["table"])
    encoders, out = encoder_comparison(rows, order=conf["order"])
    columns = [*ENCODER_COLUMNS, *encoders]
    bounds = [f"{e}_ci_{end}" for e in encoders for end in ("low", "high")]
    _write_csv(output["table"], columns + bounds, out)

    lines = [
        f"# {dataset}: encoders on the last conv layer (auc)",
        "",
        "Each network's last conv layer (conv6 for AMOSNet/HybridNet, conv5 for CaffeNet/"
        "PlaceNet; crosslayer: the label ending in it, e.g. conv5+conv6), as the paper's "
        "Figure 5 compares them. `none`: the flattened layer. " + AUC_CAPTION.split(". ")[0] + ". "
        "[low, high]: the row's bootstrap interval over queries, where the table has one.",
        "",
        "| " + " | ".join(columns[1:]) + " |",
        "|" + "|".join(["---"] * (len(columns) - 1)) + "|",
    ]
    lines += ["| " + " | ".join(_cell(r, c, encoders) for c in columns[1:]) + " |" for r in out]
    save_text(output["markdown"], "\n".join(lines) + "\n")
    encoder_figure(dataset, encoders, out, output["figure"])
    logger.info("encoder comparison of %s: %d rows, encoders %s", dataset, len(out), encoders)
    return out
