"""The report as a person sees it: its landing text (what was run, the headline table) from tiny
hand-made tables, and the browser check itself, which must fail on a broken image, on an
external link and on a figure that is not inside the file. The report of a real tiny run is
checked in the browser in test_tables.py (on that module's workflow run)."""

from __future__ import annotations

import base64
import csv
import io

import pytest
from docutils.core import publish_parts
from report_browser import browser_check, outside_references, problems

from vprscale.eval.landing import landing_text, report_landing

COLUMNS = "dataset reference query method network layer encoder weights auc auc_ci_low auc_ci_high"


def _row(query, method, network="", layer="", encoder="", weights="", auc=0.5) -> dict:
    values = ["d", "day", query, method, network, layer, encoder, weights]
    values += [f"{auc:.4f}", f"{auc - 0.05:.4f}", f"{auc + 0.05:.4f}"]
    return dict(zip(COLUMNS.split(), values, strict=True))


def _model(name, network, weights, control=False) -> dict:
    return {"name": name, "network": network, "weights": weights, "control": control,
            "layers": ["conv5"]}  # fmt: skip


RUN = {
    "dataset": {
        "name": "d",
        "kind": "synthetic_route",
        "source": "generated offline",
        "pairs": [["day", "night"], ["day", "dusk"]],
    },
    "methods": ["sad", "cnn"],
    "encoders": ["multiscale"],
    "sequence": [],
    "models": [
        _model("amosnet", "amosnet", "trained:amos"),
        _model("amosnet_random", "amosnet", "random-init", control=True),
        _model("fractal_caffenet", "caffenet", "fractal-pretrain"),
    ],
    "evaluation": {"recall_ks": [1, 5], "bootstrap": 100, "ci": 0.95},
}
ROWS = [
    _row("night", "sad", auc=0.30),
    _row("night", "cnn", "amosnet", "conv5", "multiscale", "trained:amos", 0.20),
    _row("night", "cnn", "amosnet", "conv5", "multiscale", "random-init", 0.45),
    _row("dusk", "sad", auc=0.90),
    _row("dusk", "cnn", "amosnet", "conv5", "multiscale", "trained:amos", 0.60),
]


def _html(rst: str) -> str:
    """The rst as the report renders it; a docutils warning (a bad table, say) fails the test."""
    return publish_parts(rst, writer="html", settings_overrides={"halt_level": 2})["body"]


def test_landing_says_what_was_run_and_gives_the_headline_with_weights():
    rst = landing_text(RUN, ROWS)
    html = _html(rst)
    assert rst.index("What was run on d") < rst.index("Headline: d")
    assert "pairs: ``day`` → ``night``, ``day`` → ``dusk``." in rst
    assert "<tt" in html or "<code" in html  # names as literals
    # every model with its weights and its role
    assert "``trained:amos``\n     - trained" in rst
    assert "``random-init``\n     - random-init control" in rst
    assert "``fractal-pretrain``\n     - pre-trained" in rst
    # the headline: one row per pair, each family's best with its interval, the best row named
    # with its weights; a control that beats everything is named as the control it is
    night = rst[rst.index("   * - ``day`` → ``night``") :].split("   * -")[1]
    assert "0.300 [0.250, 0.350]" in night  # pixel
    assert "0.200 [0.150, 0.250]" in night  # CNN trained
    assert "0.450 [0.400, 0.500]" in night  # CNN control
    assert "weights random (random-init control)" in night
    dusk = rst[rst.index("   * - ``day`` → ``dusk``") :]
    assert dusk.rstrip().endswith("- sad")  # the best row of dusk; no control row there
    assert "``auc`` (area under the precision-recall curve" in rst  # the definition it uses


def test_landing_of_an_empty_table_and_a_bad_metric():
    assert "has no ``auc`` values" in landing_text(RUN, [])
    with pytest.raises(ValueError, match="metric 'auc_pr' is not one of auc, auc_vprbench"):
        landing_text(RUN, ROWS, metric="auc_pr")


def test_report_landing_takes_the_table_of_its_dataset_only(tmp_path):
    table = tmp_path / "e.csv"
    with open(table, "w", newline="") as fh:
        writer = csv.DictWriter(fh, COLUMNS.split())
        writer.writeheader()
        writer.writerows(ROWS)
    conf = {"run": RUN, "metric": "auc"}
    with pytest.raises(ValueError, match=r"e.csv is not the table of dataset 'd'"):
        report_landing(conf, {"table": str(table)}, {"rst": str(tmp_path / "x.rst")})
    good = tmp_path / "d.csv"
    table.rename(good)
    report_landing(conf, {"table": str(good)}, {"rst": str(tmp_path / "d.rst")})
    assert "Headline: d" in (tmp_path / "d.rst").read_text()


# ---- the browser check on hand-made pages ---------------------------------------------------
def _png_uri() -> str:
    from PIL import Image

    buf = io.BytesIO()
    Image.new("RGB", (7, 5), (200, 30, 30)).save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def _page(tmp_path, body: str, name="page.html"):
    path = tmp_path / name
    path.write_text(f"<!doctype html><html><head><title>t</title></head><body>{body}</body></html>")
    return path


def test_a_page_of_embedded_images_and_anchors_passes(tmp_path, chromium):
    page = _page(
        tmp_path,
        f'<h1>Results</h1><a href="#x">x</a> <a href="javascript:void(0)">y</a>'
        f'<img src="{_png_uri()}">',
    )
    assert outside_references(page.read_text()) == []
    check = browser_check(chromium, page, tmp_path)
    assert check["headings"] == ["Results"]
    assert [img["width"] for img in check["images"]] == [7]
    assert problems(check) == []


def test_a_broken_image_fails(tmp_path, chromium):
    broken = "data:image/png;base64," + base64.b64encode(b"\x89PNG\r\n\x1a\nnot a png").decode()
    page = _page(tmp_path, f'<h1>Results</h1><img src="{broken}">')
    assert outside_references(page.read_text()) == []  # inside the file, but it does not load
    found = problems(browser_check(chromium, page, tmp_path))
    assert len(found) == 1 and "did not load" in found[0], found


def test_an_external_link_and_an_image_beside_the_file_fail(tmp_path, chromium):
    from PIL import Image

    Image.new("RGB", (4, 4)).save(tmp_path / "figure.png")
    page = _page(
        tmp_path,
        '<h1>Results</h1><a href="https://example.org/paper.pdf">paper</a>'
        '<img src="figure.png"><link rel="stylesheet" href="style.css">'
        "<style>body { background: url('bg.png') }</style>",
    )
    found = outside_references(page.read_text())
    assert len(found) == 4, found
    assert any("https://example.org/paper.pdf" in f for f in found)
    assert any("'figure.png'" in f for f in found) and any("'bg.png'" in f for f in found)
    # in the browser: the image beside the file loads, but from outside the file (a report
    # that shows its figures only beside its results folder)
    check = browser_check(chromium, page, tmp_path)
    assert [img["width"] for img in check["images"]] == [4]
    found = problems(check)
    assert found == ["<img> src='figure.png' is not data: or blob:"], found


def test_an_embedded_html_result_with_an_external_link_fails():
    inner = '<table><tr><td><a href="http://example.org/x">x</a></td></tr></table>'
    uri = "data:text/html;charset=utf8;base64," + base64.b64encode(inner.encode()).decode()
    html = (
        "<html><body><script>\nvar results = "
        + f'{{"results/tables/d.html": {{"data_uri": "{uri}"}}, '
        + '"results/x.png": {"data_uri": "x.png"}};\n</script></body></html>'
    )
    found = outside_references(html)
    assert any("embedded results/tables/d.html" in f and "example.org" in f for f in found)
    assert any("result results/x.png is not embedded" in f for f in found)
