"""AUC tables: one table per dataset, merged into auc.csv; R@K columns follow recall_ks; report."""

import base64
import csv
import json
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import yaml

from vprscale.eval.bootstrap import BOOTSTRAP_METRICS, ci_columns
from vprscale.eval.tables import (
    AUC_CAPTION,
    CI_COLUMNS,
    KEY,
    auc_table,
    dataset_table,
    markdown_table,
    merge_tables,
    table_columns,
)

REPO = Path(__file__).resolve().parents[1]
SNAKEFILE = REPO / "workflow" / "Snakefile"
DESIGN_COLUMNS = (
    "dataset reference query method network layer encoder weights auc auc_vprbench recall_at_1 "
    "recall_at_100p n_queries"
).split()


def record(dataset="alpha", query="night", method="sad", ks=(1, 5, 10), **extra) -> dict:
    """An evaluation record as the evaluate stage writes it."""
    return {
        "dataset": dataset,
        "reference": "day",
        "query": query,
        "method": method,
        "network": "",
        "layer": "",
        "encoder": "",
        "weights": "",
        "auc": 0.5,
        "auc_vprbench": 0.75,
        **{f"recall_at_{k}": min(1.0, 0.5 + 0.01 * k) for k in ks},
        "recall_at_100p": 0.125,
        "n_queries": 12,
        "n_queries_with_match": 12,
        "ground_truth": "frame-aligned, +-2 frames",
        "curve": {"precision": [1.0, 0.5], "recall": [0.0, 1.0]},
        **extra,
    }


def write_records(folder: Path, records: list[dict]) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, rec in enumerate(records):
        path = folder / f"{i}.json"
        path.write_text(json.dumps(rec))
        paths.append(path)
    return paths


def run_dataset_table(records: list[Path], dataset: str, ks, table: Path, md: Path, html: Path):
    """The dataset_table stage on these files (its conf, inputs and output as the rule has them)."""
    dataset_table(
        {"dataset": dataset, "recall_ks": list(ks)},
        {"records": [str(p) for p in records]},
        {"table": str(table), "markdown": str(md), "html": str(html)},
    )


def make_table(folder: Path, dataset: str, ks, records: list[dict]) -> Path:
    """Write ``folder/{dataset}.csv`` (and .md, .html) with the dataset_table stage."""
    paths = write_records(folder / "records" / dataset, records)
    table = folder / f"{dataset}.csv"
    run_dataset_table(
        paths, dataset, ks, table, folder / f"{dataset}.md", folder / f"{dataset}.html"
    )
    return table


def read_csv(path: Path) -> tuple[list[str], list[dict]]:
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        return list(reader.fieldnames), list(reader)


def write_csv(path: Path, columns: list[str], rows: list[dict]) -> Path:
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
    return path


# ---- unit tests of the tables ------------------------------------------------------------------
def test_recall_ks_1_20_gives_recall_at_1_and_20_columns_and_no_recall_at_5(tmp_path):
    ks = [1, 20]
    table = make_table(tmp_path, "alpha", ks, [record(ks=ks), record(query="dusk", ks=ks)])
    columns, rows = read_csv(table)
    assert "recall_at_1" in columns and "recall_at_20" in columns
    assert "recall_at_5" not in columns and "recall_at_10" not in columns
    assert set(DESIGN_COLUMNS) <= set(columns)
    assert columns.index("recall_at_1") < columns.index("recall_at_20")
    assert columns.index("recall_at_20") < columns.index("recall_at_100p")
    assert [r["query"] for r in rows] == ["dusk", "night"]  # sorted by key
    assert rows[0]["recall_at_20"] == "0.7000"
    md = (tmp_path / "alpha.md").read_text()
    assert "| R@1 | R@20 | R@100P |" in md and "R@5" not in md
    assert "R@20" in (tmp_path / "alpha.html").read_text()


def test_recall_at_1_is_always_a_column(tmp_path):
    table = make_table(tmp_path, "alpha", [5], [record(ks=[5])])
    columns, rows = read_csv(table)
    assert columns[columns.index("recall_at_1") + 1] == "recall_at_5"
    assert rows[0]["recall_at_1"] == ""


def test_two_dataset_tables_merge_with_the_union_of_their_ks(tmp_path):
    alpha = make_table(
        tmp_path, "alpha", [1, 20], [record(ks=[1, 20]), record(method="seqslam", ks=[1, 20])]
    )
    beta = make_table(tmp_path, "beta", [1, 5], [record("beta", ks=[1, 5])])
    out = tmp_path / "auc.csv"
    merge_tables([beta, alpha], out)
    columns, rows = read_csv(out)
    assert columns == table_columns([1, 5, 20])
    assert [(r["dataset"], r["method"]) for r in rows] == [
        ("alpha", "sad"),
        ("alpha", "seqslam"),
        ("beta", "sad"),
    ]
    by = {r["dataset"]: r for r in rows}
    assert by["alpha"]["recall_at_5"] == "" and by["alpha"]["recall_at_20"] == "0.7000"
    assert by["beta"]["recall_at_20"] == "" and by["beta"]["recall_at_5"] == "0.5500"
    assert by["beta"]["auc"] == "0.5000" and by["beta"]["n_queries"] == "12"


def test_auc_table_stage_merges_its_tables_input(tmp_path):
    alpha = make_table(tmp_path, "alpha", [1, 5], [record(ks=[1, 5])])
    beta = make_table(tmp_path, "beta", [1], [record("beta", ks=[1])])
    merge_tables([alpha, beta], tmp_path / "merged.csv")
    rows = auc_table({}, {"tables": [str(alpha), str(beta)]}, str(tmp_path / "auc.csv"))
    assert [r["dataset"] for r in rows] == ["alpha", "beta"]
    assert (tmp_path / "auc.csv").read_bytes() == (tmp_path / "merged.csv").read_bytes()


def test_merge_keeps_columns_it_does_not_know(tmp_path):
    alpha = make_table(tmp_path, "alpha", [1], [record()])
    columns, rows = read_csv(alpha)
    rows[0]["peak_memory_mb"] = "12"
    write_csv(alpha, [*columns, "peak_memory_mb"], rows)
    merge_tables([alpha], tmp_path / "auc.csv")
    columns, rows = read_csv(tmp_path / "auc.csv")
    assert columns[-1] == "peak_memory_mb" and rows[0]["peak_memory_mb"] == "12"


def test_a_duplicate_key_is_an_error_naming_the_file(tmp_path):
    alpha = make_table(tmp_path, "alpha", [1], [record()])
    columns, rows = read_csv(alpha)
    write_csv(alpha, columns, rows + rows)
    with pytest.raises(ValueError, match=re.escape(str(alpha)) + ".*second row"):
        merge_tables([alpha], tmp_path / "auc.csv")
    other = tmp_path / "elsewhere" / "alpha.csv"
    other.parent.mkdir()
    write_csv(other, columns, rows)
    write_csv(alpha, columns, rows)
    with pytest.raises(ValueError, match=re.escape(str(other)) + ".*also in"):
        merge_tables([alpha, other], tmp_path / "auc.csv")
    assert not (tmp_path / "auc.csv").exists()


def test_a_dataset_column_unlike_the_file_name_is_an_error_naming_the_file(tmp_path):
    alpha = make_table(tmp_path, "alpha", [1], [record()])
    beta = write_csv(tmp_path / "beta.csv", *read_csv(alpha))  # alpha's rows under beta's name
    with pytest.raises(ValueError, match=re.escape(str(beta)) + ".*'alpha'.*'beta'"):
        merge_tables([alpha, beta], tmp_path / "auc.csv")


def test_a_record_of_another_dataset_or_without_a_requested_k_is_an_error(tmp_path):
    paths = write_records(tmp_path / "r1", [record("beta")])
    with pytest.raises(ValueError, match=re.escape(str(paths[0]))):
        run_dataset_table(
            paths, "alpha", [1], *(tmp_path / f"a.{e}" for e in "csv md html".split())
        )
    paths = write_records(tmp_path / "r2", [record(ks=[1, 5])])
    with pytest.raises(ValueError, match=re.escape(str(paths[0])) + ".*recall_at_20"):
        run_dataset_table(
            paths, "alpha", [1, 20], *(tmp_path / f"a.{e}" for e in "csv md html".split())
        )


def test_markdown_shows_queries_with_match_only_when_it_differs():
    same = [record(), record(query="dusk")]
    md = markdown_table("alpha", same, [1, 5, 10])
    assert "with match" not in md
    assert "auc_vprbench" in md and "recall over all queries that have a true match" in md
    differs = [record(), record(query="dusk", n_queries_with_match=9)]
    md = markdown_table("alpha", differs, [1, 5, 10])
    header = next(line for line in md.splitlines() if line.startswith("| reference"))
    assert header.endswith("| queries | with match |")
    assert "| 12 | 9 |" in md and "| 12 | 12 |" in md
    assert "auc_vprbench" in md and "recall over all queries that have a true match" in md


def with_ci(**extra) -> dict:
    """A record with bootstrap intervals, as the evaluate stage writes it with the bootstrap on."""
    bounds = {
        "auc_ci_low": 0.4,
        "auc_ci_high": 0.6,
        "auc_vprbench_ci_low": 0.7,
        "auc_vprbench_ci_high": 0.8,
        "recall_at_1_ci_low": 0.45,
        "recall_at_1_ci_high": 0.55,
    }
    return record(**bounds, bootstrap_resamples=1000, bootstrap_seed=0, ci_level=0.95, **extra)


def test_interval_columns_follow_the_metrics_and_are_named_as_in_the_records():
    assert CI_COLUMNS == [c for name in BOOTSTRAP_METRICS for c in ci_columns(name)]
    columns = table_columns([1, 5])
    assert columns[columns.index("recall_at_100p") + 1 :][:7] == [*CI_COLUMNS, "n_queries"]
    assert columns.index("recall_at_5") < columns.index("auc_ci_low")


def test_intervals_in_the_csv_and_in_the_cells(tmp_path):
    table = make_table(tmp_path, "alpha", [1, 5], [with_ci(), record(query="dusk")])
    columns, rows = read_csv(table)
    assert columns == table_columns([1, 5])
    by = {r["query"]: r for r in rows}
    assert by["night"]["auc_ci_low"] == "0.4000" and by["night"]["recall_at_1_ci_high"] == "0.5500"
    assert all(by["dusk"][c] == "" for c in CI_COLUMNS)  # a record without intervals: blank
    md = (tmp_path / "alpha.md").read_text()
    assert "| 0.500 [0.400, 0.600] | 0.750 [0.700, 0.800] | 0.510 [0.450, 0.550] | 0.550 |" in md
    assert "| 0.500 | 0.750 | 0.510 | 0.550 |" in md  # dusk: no brackets
    assert "95% percentile bootstrap interval over queries (1000 resamples" in md
    html_page = (tmp_path / "alpha.html").read_text()
    assert "0.500 [0.400, 0.600]" in html_page and "95% percentile bootstrap" in html_page
    # without any interval the caption does not mention brackets
    assert "bootstrap" not in markdown_table("alpha", [record()], [1])


def test_old_tables_without_intervals_merge_blank(tmp_path):
    alpha = make_table(tmp_path, "alpha", [1], [with_ci()])
    beta = make_table(tmp_path, "beta", [1], [record("beta")])
    columns, rows = read_csv(beta)
    old = [c for c in columns if c not in CI_COLUMNS]  # as written before the intervals
    write_csv(beta, old, [{c: r[c] for c in old} for r in rows])
    out = tmp_path / "auc.csv"
    merge_tables([alpha, beta], out)
    columns, rows = read_csv(out)
    assert columns == table_columns([1])
    by = {r["dataset"]: r for r in rows}
    assert by["alpha"]["auc_ci_high"] == "0.6000"
    assert all(by["beta"][c] == "" for c in CI_COLUMNS)


def test_caption_states_the_conventions():
    assert "matching='single'" in AUC_CAPTION and "matching='multi'" in AUC_CAPTION
    assert "not all queries as in VPR-Bench" in AUC_CAPTION
    assert "lowest reference index first" in AUC_CAPTION
    soft = markdown_table("alpha", [record(ground_truth="frame-aligned, +-2 frames (soft +-8)")])
    assert "references inside it but outside the hard tolerance are ignored" in soft
    assert "ignored" not in markdown_table("alpha", [record()])


# ---- end to end: two configs one after the other in one working directory --------------------
def tiny(name: str, seed: int, recall_ks: list[int]) -> dict:
    return {
        "datasets": {
            name: {
                "kind": "synthetic_route",
                "generate": {
                    "seed": seed,
                    "n_frames": 12,
                    "image_size": [64, 48],
                    "traverses": {
                        "day": {"condition": "day", "lateral_offset_m": 0.0},
                        "night": {"condition": "night", "lateral_offset_m": 0.0},
                    },
                },
                "ground_truth": {"type": "frame_aligned", "tolerance": 1},
            }
        },
        "webcams": {},
        "methods": ["sad"],
        "evaluation": {"recall_ks": recall_ks},
    }


def snakemake(workdir: Path, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "snakemake", "-s", str(SNAKEFILE), "--directory", str(workdir)]
    proc = subprocess.run([*cmd, "--cores", "2", *args], capture_output=True, text=True)
    if check and proc.returncode != 0:
        raise AssertionError(f"snakemake {' '.join(args)} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    workdir = tmp_path_factory.mktemp("two_configs")
    configs = {"a.yaml": tiny("alpha", 1, [1, 20]), "b.yaml": tiny("beta", 2, [1, 5])}
    # the default config/config.yaml of this working directory: a dataset never run here
    (workdir / "config").mkdir()
    configs["config/config.yaml"] = tiny("gamma", 3, [1])
    for name, config in configs.items():
        (workdir / name).write_text(yaml.safe_dump(config))
    snakemake(workdir, "--configfile", str(workdir / "a.yaml"))
    snakemake(workdir, "--configfile", str(workdir / "b.yaml"))
    return workdir


def test_runs_of_two_configs_add_up_in_auc_csv(two_runs):
    tables = two_runs / "results" / "tables"
    columns, rows = read_csv(tables / "auc.csv")
    assert {r["dataset"] for r in rows} == {"alpha", "beta"}
    assert len(rows) == 2 and all(r["method"] == "sad" and r["query"] == "night" for r in rows)
    assert set(DESIGN_COLUMNS) <= set(columns)
    assert [c for c in columns if c.startswith("recall_at_") and "_ci_" not in c] == [
        "recall_at_1",
        "recall_at_5",
        "recall_at_20",
        "recall_at_100p",
    ]
    by = {r["dataset"]: r for r in rows}
    # the default bootstrap (evaluation.bootstrap unset) fills the interval columns
    for r in rows:
        for name in ("auc", "auc_vprbench", "recall_at_1"):
            low, high = float(r[f"{name}_ci_low"]), float(r[f"{name}_ci_high"])
            assert low <= float(r[name]) <= high
    assert by["alpha"]["recall_at_5"] == "" and by["alpha"]["recall_at_20"] != ""
    assert by["beta"]["recall_at_20"] == "" and by["beta"]["recall_at_5"] != ""
    assert "recall_at_5" not in read_csv(tables / "alpha.csv")[0]
    assert "R@20" in (tables / "alpha.md").read_text()
    # the first config again: nothing to do, its dataset and the other's stay in auc.csv
    dry = snakemake(two_runs, "-n", "--configfile", str(two_runs / "a.yaml"))
    assert "Nothing to be done" in dry.stdout + dry.stderr


def embedded_results(report: Path) -> dict:
    text = report.read_text()
    return json.loads(re.search(r"var results = (\{.*?\});\n", text).group(1))


def decode(data_uri: str) -> str:
    return base64.b64decode(data_uri.rpartition("base64,")[2]).decode()


@pytest.fixture(scope="module")
def beta_report(two_runs) -> Path:
    """The report of the second config's run (dataset beta)."""
    snakemake(two_runs, "--report", "results/report.html", "--configfile", str(two_runs / "b.yaml"))
    return two_runs / "results" / "report.html"


def test_report_of_the_run_config_has_the_markdown_tables_and_the_description(
    two_runs, beta_report
):
    report = beta_report
    results = embedded_results(report)
    assert {"results/tables/auc.csv", "results/tables/beta.md", "results/tables/beta.html"} <= set(
        results
    )
    md = decode(results["results/tables/beta.md"]["data_uri"])
    assert "# beta: AUC per method" in md and "| R@1 | R@5 | R@100P |" in md
    assert "<table>" in decode(results["results/tables/beta.html"]["data_uri"])
    assert "auc_vprbench" in results["results/tables/beta.md"]["caption"]
    assert "reproduces and extends Chen et al." in report.read_text()  # workflow description

    snakemake(two_runs, "--report", "results/report.zip", "--configfile", str(two_runs / "a.yaml"))
    with zipfile.ZipFile(two_runs / "results" / "report.zip") as zf:
        mds = [n for n in zf.namelist() if n.endswith("alpha.md")]
        assert mds and "| R@1 | R@20 | R@100P |" in zf.read(mds[0]).decode()


def test_report_opens_on_the_results_and_shows_its_figures_in_a_browser(
    beta_report, chromium, tmp_path
):
    """Issue 15.2: one self-contained file that opens on what was run and the headline table
    (not the rule graph), every figure decoded by the browser, nothing outside the file."""
    from PIL import Image
    from report_browser import browser_check, outside_references, problems, screenshot

    html = beta_report.read_text()
    assert outside_references(html) == []
    results = embedded_results(beta_report)
    for path, record in results.items():  # every caption names its AUC definition, or none
        caption = " ".join(record["caption"].split())
        assert "recall over all queries" in caption or "no auc" in caption.lower(), path
    categories = json.loads(re.search(r"var categories = (\{.*?\});\n", html).group(1))
    assert sorted(categories) == ["Figures · beta", "Tables · all datasets", "Tables · beta"]
    assert sorted(categories["Figures · beta"]) == [
        "1 summary, best of each family",
        "4 precision-recall",
        "5 similarity matrices",
    ]
    check = browser_check(chromium, beta_report, tmp_path)
    assert problems(check) == []
    headings = check["headings"]
    assert headings.index("What was run on beta") < headings.index("Headline: beta"), headings
    assert not check["rulegraph_visible"]
    assert set(check["figures"]) == {
        "results/figures/beta/summary.png",
        "results/figures/beta/day/night/pr.png",
        "results/figures/beta/day/night/similarity.png",
    }
    assert check["viewer"]["width"] > 100  # a figure shown through the report's own viewer
    shot = screenshot(chromium, beta_report, tmp_path / "report.png")
    with Image.open(shot) as img:
        assert img.size == (1400, 1000)
        assert len(img.convert("RGB").getcolors(maxcolors=1 << 20)) > 50  # not a blank page


def test_report_without_the_run_configfile_stops_naming_it(two_runs):
    proc = snakemake(two_runs, "--report", "results/report.html", check=False)
    assert proc.returncode != 0
    lines = [line for line in (proc.stdout + proc.stderr).splitlines() if "report file(s)" in line]
    assert len(lines) == 1, proc.stdout + proc.stderr
    assert "results/tables/gamma.csv" in lines[0]
    assert "snakemake --report results/report.html --configfile b.yaml" in lines[0]


def test_report_of_tables_from_another_run_stops(two_runs):
    """Issue 13.4: beta's table was made with methods [sad]; a report of a config with more
    methods embedded it as that config's, with no warning."""
    more = {**tiny("beta", 2, [1, 5]), "methods": ["sad", "seqslam_improved"]}
    more["seqslam"] = {"sequence_length": 4}
    (two_runs / "more.yaml").write_text(yaml.safe_dump(more))
    proc = snakemake(
        two_runs,
        "--report",
        "results/r.html",
        "--configfile",
        str(two_runs / "more.yaml"),
        check=False,
    )
    assert proc.returncode != 0
    lines = [x for x in (proc.stdout + proc.stderr).splitlines() if "not made by this config" in x]
    assert len(lines) == 1, proc.stdout + proc.stderr
    assert (
        "results/tables/beta.csv has 1 row(s) (sad 1) where this config makes 2 row(s)" in lines[0]
    )
    assert not (two_runs / "results" / "r.html").exists()


def test_rows_that_leave_a_table_are_named(two_runs):
    """Issue 13.5: rerunning a dataset with fewer methods dropped its earlier rows silently."""
    snakemake(two_runs, "--configfile", str(two_runs / "more.yaml"))
    tables = two_runs / "results" / "tables"
    assert {r["method"] for r in read_csv(tables / "beta.csv")[1]} == {"sad", "seqslam_improved"}
    proc = snakemake(two_runs, "--configfile", str(two_runs / "b.yaml"))
    out = proc.stdout + proc.stderr
    assert "1 row(s) of the previous results/tables/beta.csv are not in it any more" in out, out
    assert "method='seqslam_improved'" in out
    assert "1 row(s) of the previous results/tables/auc.csv are not in it any more" in out
    assert {r["method"] for r in read_csv(tables / "beta.csv")[1]} == {"sad"}
    # the end of the run: a line per pair, and where the tables and the report are
    summary = out[out.index("\nSummary: ") :]
    assert re.search(
        r"\nbeta:\n  day -> night: best sad \d\.\d{3} \[\d\.\d{3}, \d\.\d{3}\]\n", summary
    )
    assert "Tables: results/tables/" in summary
    assert "snakemake --report results/report.html --configfile b.yaml" in summary


def test_auc_is_not_a_dataset_name(tmp_path):
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(tiny("auc", 1, [1])))
    proc = snakemake(tmp_path, "-n", "--configfile", str(tmp_path / "config.yaml"), check=False)
    assert proc.returncode != 0
    assert "dataset name 'auc' is reserved" in proc.stdout + proc.stderr


def cnn_record(model: str, weights: str = "random-init", auc: float = 0.5) -> dict:
    labels = {"network": "amosnet", "layer": "conv5", "encoder": "multiscale", "weights": weights}
    return record(method="cnn", model=model, **{**labels, "auc": auc})


def test_two_controls_of_one_network_are_two_rows_named_by_their_model(tmp_path):
    """Random-init controls of several seeds share network, layer, encoder and weights: the
    model's name keeps their rows apart (it once collided into 'a second record')."""
    table = make_table(
        tmp_path, "alpha", [1], [cnn_record("amosnet_random", auc=0.1), cnn_record("s1", auc=0.2)]
    )
    columns, rows = read_csv(table)
    assert columns[:9] == KEY and KEY[4] == "model"
    got = [(r["model"], r["auc"]) for r in rows]
    assert got == [("amosnet_random", "0.1000"), ("s1", "0.2000")]
    assert "| cnn | amosnet_random | amosnet | conv5 |" in (tmp_path / "alpha.md").read_text()
    paths = write_records(tmp_path / "twice", [cnn_record("s1"), cnn_record("s1")])
    with pytest.raises(ValueError, match="a second record for .*model='s1'"):
        run_dataset_table(paths, "alpha", [1], *(tmp_path / f"t.{e}" for e in ("csv", "md", "h")))


def test_old_tables_without_the_model_column_merge_with_it_blank(tmp_path):
    alpha = make_table(tmp_path, "alpha", [1], [cnn_record("amosnet_random")])
    beta = make_table(tmp_path, "beta", [1], [record("beta", method="cnn", network="amosnet")])
    columns, rows = read_csv(beta)
    old = [c for c in columns if c != "model"]  # as written before tables named the model
    write_csv(beta, old, [{c: r[c] for c in old} for r in rows])
    out = tmp_path / "auc.csv"
    merge_tables([alpha, beta], out)
    columns, rows = read_csv(out)
    assert columns == table_columns([1])
    assert {r["dataset"]: r["model"] for r in rows} == {"alpha": "amosnet_random", "beta": ""}


def test_row_keys_kept_before_the_model_column_compare_on_the_columns_they_had(tmp_path, caplog):
    """A rows file of a version whose key had no model: its rows are not reported as dropped
    when the rerun only adds the model, and a row that did leave is still named."""
    from vprscale.eval.tables import report_dropped_rows, rows_file

    table = tmp_path / "alpha.csv"
    rows = [dict(record(), model=""), dict(cnn_record("amosnet_random"))]
    old = [[str(r[c]) for c in KEY if c != "model"] for r in rows]
    gone = ["alpha", "day", "fog", "sad", "", "", "", ""]
    rows_file(table).write_text(json.dumps([*old, gone]))
    with caplog.at_level("WARNING"):
        dropped = report_dropped_rows(table, rows, "why")
    assert dropped == [tuple(gone)]
    assert "1 row(s) of the previous" in caplog.text and "query='fog'" in caplog.text
    assert len(json.loads(rows_file(table).read_text())[0]) == len(KEY)  # kept in the new form
