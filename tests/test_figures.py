"""Figures drawn from tiny hand-made tables: what each one draws, and that it draws it."""

from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest

from vprscale.eval.layers import LAYER_COLUMNS, draw_layer_figure, layer_figure, layer_rows
from vprscale.eval.style import NETWORK_COLOURS, network_colour, short_weights

COLUMNS = [
    "dataset", "reference", "query", "method", "model", "network", "layer", "encoder", "weights"
]  # fmt: skip


def _row(query, method, network="", layer="", encoder="", weights="", auc=0.5, ci=True, model=None):
    if model is None:  # the default config's names: amosnet, and its control amosnet_random
        model = network + ("_random" if weights == "random-init" else "") if network else ""
    values = ["d", "day", query, method, model, network, layer, encoder, weights]
    r = dict(zip(COLUMNS, values, strict=True))
    r.update(auc=f"{auc:.4f}", auc_vprbench="0.9", recall_at_1="0.4")
    r.update(
        auc_ci_low=f"{auc - 0.05:.4f}" if ci else "", auc_ci_high=f"{auc + 0.05:.4f}" if ci else ""
    )
    return r


def _table():
    rows = [_row("night", "sad", auc=0.35), _row("night", "seqslam_improved", auc=0.87)]
    for layer, auc in (("conv3", 0.10), ("conv5", 0.30), ("conv6", 0.20), ("fc7", 0.05)):
        encoder = "none" if layer == "fc7" else "multiscale"
        for weights, value in (("trained:amos", auc), ("random-init", auc / 2)):
            rows.append(_row("night", "cnn", "amosnet", layer, encoder, weights, value))
    rows.append(_row("night", "cnn", "amosnet", "conv5", "holistic", "trained:amos", 0.99))
    rows.append(_row("night", "cnn", "amosnet", "conv5", "none", "trained:amos", 0.98))
    rows.append(_row("night", "cnn", "caffenet", "fc6", "none", "fractal-pretrain", 0.15))
    rows.append(_row("night", "cnn+seq", "amosnet", "conv5", "multiscale", "trained:amos", 0.77))
    rows.append(_row("dusk", "sad", auc=0.95))
    return rows


def test_layer_rows_pair_each_network_with_its_control_in_the_papers_columns():
    data = layer_rows(_table(), "multiscale", "auc")
    assert set(data) == {("day", "night"), ("day", "dusk")}
    night = data[("day", "night")]
    assert night["lines"] == {"sad": 0.35, "seqslam_improved": 0.87}  # cnn+seq is no line
    amos = night["bars"][("amosnet", "trained:amos", "amosnet")]
    assert amos["conv5"] == pytest.approx((0.30, 0.25, 0.35))  # multiscale, not holistic/none
    assert amos["fc7"][0] == pytest.approx(0.05)  # fc layers are flat (encoder none)
    control = night["bars"][("amosnet", "random-init", "amosnet_random")]
    assert control["conv5"][0] == pytest.approx(0.15)
    caffenet = ("caffenet", "fractal-pretrain", "caffenet")
    assert set(night["bars"][caffenet]) == {"conv6"}  # fc6 -> "Conv6"
    assert data[("day", "dusk")]["bars"] == {}
    holistic = layer_rows(_table(), "holistic", "auc")[("day", "night")]["bars"]
    assert holistic[("amosnet", "trained:amos", "amosnet")]["conv5"][0] == pytest.approx(0.99)
    assert LAYER_COLUMNS == ("conv3", "conv4", "conv5", "conv6", "fc7", "fc8")


def test_layer_figure_rule_writes_png_and_svg(tmp_path):
    table = tmp_path / "d.csv"
    rows = _table() + [_row("fog", "cnn", "placenet", "conv3", "multiscale", "x", 0.2, ci=False)]
    with open(table, "w", newline="") as fh:
        writer = csv.DictWriter(fh, list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    out = {"png": tmp_path / "f" / "layers.png", "svg": tmp_path / "f" / "layers.svg"}
    conf = {"dataset": "d", "encoder": "multiscale", "metric": "auc"}
    data = layer_figure(conf, {"table": str(table)}, out)
    assert out["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    svg = out["svg"].read_text()
    assert svg.lstrip().startswith("<?xml") and "<svg" in svg
    assert "random-init" in svg and "seqslam_improved" in svg  # the legend names weights
    # no interval: bars without errors
    assert ("placenet", "x", "placenet") in data[("day", "fog")]["bars"]
    with pytest.raises(ValueError, match="metric must be one of"):
        draw_layer_figure("d", rows, tmp_path / "x.png", metric="precision")


def test_one_colour_per_network_everywhere_and_short_weight_labels():
    assert network_colour("amosnet") == NETWORK_COLOURS["amosnet"]
    assert network_colour("mynet") == network_colour("mynet")
    assert len(set(NETWORK_COLOURS.values())) == len(NETWORK_COLOURS)
    assert short_weights("fractal-pretrain+trained:synthetic_amos") == "fractal+tr:synthetic_amos"


def test_pr_labels_tell_a_trained_network_from_its_control(tmp_path):
    import json

    from vprscale.eval.figures import pr_figure, pr_label

    base = {"dataset": "d", "reference": "day", "query": "night", "auc": 0.25}
    base["curve"] = {"recall": [0.0, 0.5], "precision": [1.0, 0.5]}
    recs = [
        {
            **base,
            "method": "cnn",
            "network": "amosnet",
            "layer": "conv5",
            "encoder": "none",
            "weights": w,
        }
        for w in ("trained:synthetic_amos", "random-init")
    ] + [{**base, "method": "sad"}]
    labels = [pr_label(r) for r in recs]
    assert labels == [
        "cnn amosnet conv5/none [tr:synthetic_amos] (AUC 0.250)",
        "cnn amosnet conv5/none [random] (AUC 0.250)",
        "sad (AUC 0.250)",
    ]
    paths = []
    for i, r in enumerate(recs):
        paths.append(tmp_path / f"{i}.json")
        paths[-1].write_text(json.dumps(r))
    pr_figure({}, {"records": [str(p) for p in paths]}, str(tmp_path / "pr.png"))
    assert (tmp_path / "pr.png").read_bytes()[:4] == b"\x89PNG"


def test_pivot_puts_layers_against_networks_and_marks_what_training_buys(tmp_path):
    from vprscale.eval.pivot import DOWN, UP, pivot, pivot_table

    rows = _table()
    # conv3: trained 0.10 [0.05, 0.15] vs control 0.05: low end 0.05 is not above 0.05: no mark
    # conv5: trained 0.30 [0.25, 0.35] vs control 0.15: above; fc7 0.05 [0.00, 0.10] vs 0.025
    rows.append(_row("night", "cnn", "hybridnet", "conv5", "multiscale", "tr:x", 0.10))
    rows.append(_row("night", "cnn", "hybridnet", "conv5", "multiscale", "random-init", 0.40))
    data = pivot(rows)
    night = data[("day", "night")]
    assert list(night["encoders"]) == ["none", "multiscale", "holistic"]
    ms = night["encoders"]["multiscale"]
    assert ms["columns"] == [
        ("amosnet", "trained:amos", "amosnet"),
        ("amosnet", "random-init", "amosnet_random"),
        ("hybridnet", "tr:x", "hybridnet"),
        ("hybridnet", "random-init", "hybridnet_random"),
    ]
    assert ms["layers"] == ["conv3", "conv5", "conv6"]
    assert ms["cells"][("conv3", ("amosnet", "trained:amos", "amosnet"))][3] == ""
    assert ms["cells"][("conv5", ("amosnet", "trained:amos", "amosnet"))][3] == UP
    assert ms["cells"][("conv5", ("hybridnet", "tr:x", "hybridnet"))][3] == DOWN  # 0.15 high < 0.40
    control = ("amosnet", "random-init", "amosnet_random")
    assert ms["cells"][("conv5", control)][3] == ""  # controls unmarked
    assert [b[0] for b in night["baselines"]] == ["seqslam_improved", "sad"]
    none = night["encoders"]["none"]
    assert none["layers"] == ["conv5", "fc6", "fc7"]
    table = tmp_path / "d.csv"
    with open(table, "w", newline="") as fh:
        writer = csv.DictWriter(fh, list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    out = {"markdown": tmp_path / "d.md", "html": tmp_path / "d.html"}
    pivot_table({"dataset": "d"}, {"table": str(table)}, out)
    md = out["markdown"].read_text()
    assert (
        "| conv5 | 0.300 [0.250, 0.350] ▲ | 0.150 [0.100, 0.200] | 0.100 [0.050, 0.150] ▼ |" in md
    )
    assert "| *baselines* | seqslam_improved 0.870 [0.820, 0.920] · sad 0.350" in md
    page = out["html"].read_text()
    assert page.startswith("<!DOCTYPE html>") and "<td colspan='4'>seqslam_improved" in page


def test_summary_takes_each_familys_best_row_and_keeps_controls_apart(tmp_path):
    from vprscale.eval.summary import best_rows, summary, terminal_summary

    rows = _table()
    best = best_rows(rows)
    night = best[("day", "night")]
    assert set(night) == {"pixel", "SeqSLAM", "CNN trained", "CNN control", "CNN + sequence"}
    assert float(night["CNN trained"]["auc"]) == pytest.approx(0.99)  # holistic conv5
    assert float(night["CNN control"]["auc"]) == pytest.approx(0.15)
    assert night["SeqSLAM"]["method"] == "seqslam_improved"
    table = tmp_path / "d.csv"
    with open(table, "w", newline="") as fh:
        writer = csv.DictWriter(fh, list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    out = {"figure": tmp_path / "s.png", "markdown": tmp_path / "s.md"}
    summary({"dataset": "d"}, {"table": str(table)}, out)
    assert out["figure"].read_bytes()[:4] == b"\x89PNG"
    md = out["markdown"].read_text()
    assert "| day → night | 0.350 [0.300, 0.400] | 0.870 [0.820, 0.920] |" in md
    assert "CNN trained: cnn amosnet conv5/holistic [tr:amos]" in md
    text = terminal_summary([table, tmp_path / "missing.csv"])
    assert text.splitlines()[0] == "d:"
    night = "day -> night: best cnn amosnet conv5/holistic, weights tr:amos (trained) 0.990 [0.940,"
    assert night in text
    assert "CNN trained 0.990 vs control 0.150" in text
    assert "day -> dusk: best sad 0.950 [0.900, 1.000]" in text
    # a long dataset name's title is never cut off at the image's edges (it was, at the left)
    summary({"dataset": "nordland_64x32_upsampled_long_name"}, {"table": str(table)}, out)
    image = cv2.imread(str(out["figure"]), cv2.IMREAD_GRAYSCALE)
    edges = np.concatenate([image[:, :2].ravel(), image[:, -2:].ravel(), image[:2].ravel()])
    assert edges.min() > 240, "something is drawn on the image's edge"


def test_terminal_summary_names_a_control_that_is_best_as_one(tmp_path):
    """A random-init row that beats every other row of its pair is shown, but labelled as the
    control it is (never as if it were a trained network)."""
    from vprscale.eval.summary import terminal_summary

    rows = [
        _row("night", "sad", auc=0.10),
        _row("night", "cnn", "amosnet", "conv3", "none", "trained:amos", 0.20),
        _row("night", "cnn", "amosnet", "conv3", "none", "random-init", 0.40),
    ]
    table = tmp_path / "d.csv"
    with open(table, "w", newline="") as fh:
        writer = csv.DictWriter(fh, list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = terminal_summary([table]).splitlines()
    assert lines == [
        "d:",
        "  day -> night: best cnn amosnet_random conv3/none, weights random (random-init control) "
        "0.400 [0.350, 0.450]; CNN trained 0.200 vs control 0.400",
    ]


def test_similarity_figure_scores_each_panel_against_the_ground_truth(tmp_path):
    import numpy as np

    from vprscale.datasets.groundtruth import GroundTruth, save_ground_truth
    from vprscale.eval.similarity import _reduce, panel_label, similarity_figure
    from vprscale.match.matchfile import Matches, save_matches
    from vprscale.match.similarity import topk_from_similarity

    n = 8
    hard = sp_identity(n)
    gt = tmp_path / "gt.npz"
    save_ground_truth(gt, GroundTruth(hard=hard), {"dataset": "d", "reference": "a", "query": "b"})
    good = np.eye(n, dtype=np.float32)  # every best match true
    bad = np.roll(np.eye(n, dtype=np.float32), 1, axis=1)  # every best match one frame off
    paths = {
        "sad": tmp_path / "m" / "sad.npz",
        "cnn": tmp_path / "m" / "cnn" / "amosnet_random" / "conv5" / "none.npz",
        "topk": tmp_path / "m" / "cnn" / "amosnet" / "conv5" / "none.npz",
    }
    for p in paths.values():
        p.parent.mkdir(parents=True, exist_ok=True)
    save_matches(paths["sad"], Matches(similarity=good))
    save_matches(paths["cnn"], Matches(similarity=bad))
    save_matches(paths["topk"], Matches(topk=topk_from_similarity(good, 2)))
    scores = similarity_figure(
        {"max_side": 600},
        {"matches": [str(p) for p in paths.values()], "ground_truth": str(gt)},
        str(tmp_path / "sim.png"),
    )
    assert scores == {
        "sad": 1.0,
        "cnn amosnet_random conv5/none": 0.0,
        "cnn amosnet conv5/none": 1.0,
    }
    assert (tmp_path / "sim.png").read_bytes()[:4] == b"\x89PNG"
    assert panel_label("results/matches/d/a/b/cnn+seq/m/conv5/multiscale.npz") == (
        "cnn+seq m conv5/multiscale"
    )
    small, k = _reduce(np.arange(25, dtype=np.float32).reshape(5, 5), 2)
    assert k == 3 and small.tolist() == [[12.0, 14.0], [22.0, 24.0]]  # block max, padded
    save_matches(paths["sad"], Matches(similarity=np.zeros((n, n + 1), np.float32)))
    with pytest.raises(ValueError, match=r"sad.npz: similarity of shape \(8, 9\)"):
        similarity_figure({}, {"matches": [str(paths["sad"])], "ground_truth": str(gt)}, "x.png")


def sp_identity(n):
    import scipy.sparse as sp

    return sp.csr_array(sp.identity(n, dtype=bool, format="csr"))


def test_receptive_fields_match_alexnets_and_patches_are_the_strongest_units():
    import numpy as np

    from vprscale.deep.nets import build_network
    from vprscale.eval.internals import filter_mosaic, receptive_fields, top_patches

    rf = receptive_fields(build_network("amosnet", num_classes=2, input_size=227))
    assert rf["conv1"] == (11, 4, 5.0) and rf["pool1"] == (19, 8, 9.0)
    assert rf["conv5"][0] == 163 and rf["conv6"][0] == 195 and rf["pool6"][:2] == (227, 32)
    acts = np.zeros((3, 2, 4, 4), np.float32)
    acts[0, 1, 2, 3], acts[1, 1, 0, 0], acts[2, 1, 1, 1] = 5.0, 9.0, 1.0
    views = [np.full((16, 16, 3), i, np.uint8) for i in range(3)]
    got = top_patches(acts, views, (5, 4, 2.0), [1], k=2)[1]
    assert [v for v, _ in got] == [9.0, 5.0]  # image 1 first, then image 0
    assert got[0][1].shape == (5, 5, 3) and got[0][1][0, 0, 0] == 1  # centre (2, 2): rows 0-4
    assert got[1][1].shape == (5, 4, 3)  # centre (10, 14): columns 12-16, clipped at 16
    mosaic = filter_mosaic(np.random.default_rng(0).normal(size=(5, 3, 3, 3)))
    assert mosaic.shape == (2 * 4 + 1, 3 * 4 + 1, 3) and 0 <= mosaic.min() <= mosaic.max() <= 1


def test_heatmap_cases_are_the_first_true_match_and_the_first_failure():
    import numpy as np

    from vprscale.eval.heatmaps import choose_cases, energy_map

    truth = np.eye(4, dtype=bool)
    truth[3] = False  # query 3 has no true match: never a case
    sim = np.array(
        [[0, 1, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [1, 0, 0, 0]], dtype=np.float32
    )  # query 0 wrong (best 1), query 1 right, query 2 right
    assert choose_cases(sim, truth) == [(1, "true match"), (0, "failure")]
    assert choose_cases(np.eye(4, dtype=np.float32), np.eye(4, dtype=bool)) == [(0, "true match")]
    feature = np.zeros((2, 2, 2), np.float32)
    feature[:, 1, 1] = [3.0, 4.0]  # energy 25 at the bottom right, 0 elsewhere
    e = energy_map(feature, 8)
    assert e.shape == (8, 8) and e.max() == 1.0 and e[0, 0] == 0.0 and e[7, 7] == 1.0


def _seeded_controls():
    """amosnet trained, and three random-init controls of amosnet (seeds), at conv5."""
    rows = [_row("night", "cnn", "amosnet", "conv5", "multiscale", "trained:amos", 0.30)]
    for model, value in (("amosnet_random", 0.10), ("amosnet_seed1", 0.20), ("amosnet_s2", 0.15)):
        rows.append(_row("night", "cnn", "amosnet", "conv5", "multiscale", "random-init", value,
                         model=model))  # fmt: skip
    return rows


def test_pivot_pools_a_networks_controls_and_marks_against_all_of_them():
    from vprscale.eval.pivot import UP, _fmt, pivot

    rows = _seeded_controls()
    ms = pivot(rows)[("day", "night")]["encoders"]["multiscale"]
    pooled = ("amosnet", "random-init", "amosnet: 3 controls")
    assert ms["columns"] == [("amosnet", "trained:amos", "amosnet"), pooled]
    cell = ms["cells"][("conv5", pooled)]
    assert cell[:3] == pytest.approx([0.15, 0.10, 0.20]) and cell[4] == 3  # median, min, max
    assert _fmt(*cell) == "0.150 (0.100–0.200, n=3)"
    # trained 0.30 [0.25, 0.35]: its low end is above the highest control (0.20)
    assert ms["cells"][("conv5", ("amosnet", "trained:amos", "amosnet"))][3] == UP
    # a control seed at 0.27 puts the highest control above the trained row's low end: no mark,
    # although the median (0.175) and the first seed (0.10) alone would give one
    rows.append(_row("night", "cnn", "amosnet", "conv5", "multiscale", "random-init", 0.27,
                     model="amosnet_s3"))  # fmt: skip
    ms = pivot(rows)[("day", "night")]["encoders"]["multiscale"]
    assert ms["cells"][("conv5", ("amosnet", "trained:amos", "amosnet"))][3] == ""
    assert ms["cells"][("conv5", ("amosnet", "random-init", "amosnet: 4 controls"))][4] == 4


def test_layer_figure_draws_a_networks_controls_as_one_bar_of_their_spread(tmp_path):
    data = layer_rows(_seeded_controls(), "multiscale", "auc")
    bars = data[("day", "night")]["bars"]
    assert set(bars) == {
        ("amosnet", "trained:amos", "amosnet"),
        ("amosnet", "random-init", "amosnet: 3 controls"),
    }
    pooled = bars[("amosnet", "random-init", "amosnet: 3 controls")]["conv5"]
    assert pooled == pytest.approx((0.15, 0.10, 0.20, 3))  # median, min, max, controls
    draw_layer_figure("d", _seeded_controls(), tmp_path / "l.svg")
    assert "amosnet: 3 controls (random)" in (tmp_path / "l.svg").read_text()


def test_summary_compares_trained_with_the_best_of_several_controls():
    from vprscale.eval.summary import best_rows, row_label

    night = best_rows(_seeded_controls())[("day", "night")]
    assert float(night["CNN control"]["auc"]) == pytest.approx(0.20)
    assert row_label(night["CNN control"]) == "cnn amosnet_seed1 conv5/multiscale [random]"
    other = dict(night["CNN control"], model="seed1")
    assert row_label(other) == "cnn seed1 (amosnet) conv5/multiscale [random]"
