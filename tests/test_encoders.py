"""Encoders (multiscale, holistic, crosslayer, your own), the encoder stages and the comparison."""

import hashlib
import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from test_workflow import SNAKEFILE, read_table, snakemake, write_config

from vprscale.encoders import get_encoder, normalise
from vprscale.encoders.crosslayer import interior, local_features
from vprscale.encoders.encode import encode, encoder_specs, fit_encoder, load_state
from vprscale.encoders.pca import fit_pca
from vprscale.encoders.pooling import cell_bounds, multiscale_pool, pyramid_cells
from vprscale.eval.tables import encoder_comparison

# VPR-Bench's AMOSNet.py slices of the 13 x 13 conv5 map, copied by hand from its 30 lines:
# S=1 the whole map; S=2 0:6, 7:12; S=3 0:4, 5:8, 9:12; S=4 0:3, 4:6, 7:9, 10:12.
VPRBENCH_13 = {1: [(0, 13)], 2: [(0, 6), (7, 12)], 3: [(0, 4), (5, 8), (9, 12)]}
VPRBENCH_13[4] = [(0, 3), (4, 6), (7, 9), (10, 12)]


# --------------------------------------------------------------------------- multiscale pooling
def test_vprbench_cells_are_vprbenchs_slices_on_13x13():
    for s, slices in VPRBENCH_13.items():
        assert cell_bounds(13, s, "vprbench") == slices


def test_adaptive_cells_equal_torch_adaptive_max_pool():
    import torch

    rng = np.random.default_rng(0)
    for h, w in [(13, 13), (7, 7), (6, 9), (3, 3), (2, 5)]:
        x = rng.random((2, 3, h, w), dtype=np.float32)
        ours = multiscale_pool(x, (1, 2, 3, 4), "adaptive").reshape(2, 3, 30)
        t = torch.from_numpy(x)
        ref = torch.cat(
            [torch.nn.functional.adaptive_max_pool2d(t, s).flatten(2) for s in (1, 2, 3, 4)], 2
        )
        np.testing.assert_array_equal(ours, ref.numpy())


def test_split_cells_cover_every_row_once():
    for size in (4, 7, 13, 27):
        for s in (1, 2, 3, 4):
            bounds = cell_bounds(size, s, "split")
            assert bounds[0][0] == 0 and bounds[-1][1] == size
            assert all(a[1] == b[0] for a, b in zip(bounds, bounds[1:], strict=False))
    with pytest.raises(ValueError, match="at least 4 rows"):
        cell_bounds(3, 4, "split")
    with pytest.raises(ValueError, match="vprbench needs at least 8"):
        cell_bounds(7, 4, "vprbench")


def test_multiscale_by_hand_and_its_size():
    x = np.array([[[[1, 2, 0], [4, 0, 0], [0, 0, 9]]]], dtype=np.float32)  # 1 image, 1 map, 3x3
    # S=1: 9; S=2 adaptive over 3 rows: rows/cols 0-1 and 1-2 -> [4, 2; 4, 9]
    np.testing.assert_array_equal(multiscale_pool(x, (1, 2)), [[9, 4, 2, 4, 9]])
    # split: rows 0 and 1-2 -> [1, 2; 4, 9]
    np.testing.assert_array_equal(multiscale_pool(x, (1, 2), "split"), [[9, 1, 2, 4, 9]])
    maps = np.random.default_rng(1).random((5, 256, 13, 13), dtype=np.float32)
    enc = get_encoder("multiscale")
    out = enc.encode([maps], enc.default_conf, None)
    assert out.shape == (5, 7680)  # 256 maps x 30 cells, the paper's figure
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, rtol=1e-5)
    grid = pyramid_cells(13, 13, (1, 2, 3, 4), "vprbench")
    literal = np.stack([maps[:, :, a:b, c:d].max(axis=(2, 3)) for a, b, c, d in grid], 2)
    np.testing.assert_array_equal(
        multiscale_pool(maps, (1, 2, 3, 4), "vprbench"), literal.reshape(5, -1)
    )


# --------------------------------------------------------------------------- holistic
def test_holistic_sum_and_max_by_hand():
    x = np.arange(8, dtype=np.float32).reshape(1, 2, 2, 2)  # maps [[0,1],[2,3]], [[4,5],[6,7]]
    enc = get_encoder("holistic")
    conf = {**enc.default_conf, "normalise": "none"}
    np.testing.assert_array_equal(enc.encode([x], conf, None), [[6, 22]])
    np.testing.assert_array_equal(enc.encode([x], {**conf, "pooling": "max"}, None), [[3, 7]])
    assert not enc.fitted(enc.default_conf) and enc.fitted({**enc.default_conf, "whiten": 2})


def test_holistic_whitening_is_fitted_on_the_given_chunks_only():
    rng = np.random.default_rng(2)
    ref = rng.random((40, 6, 3, 3), dtype=np.float32)
    enc = get_encoder("holistic")
    conf = {**enc.default_conf, "whiten": 3}

    def chunks():
        yield [ref[:25]]
        yield [ref[25:]]

    state = enc.fit(chunks, conf)
    out = enc.encode([ref], {**conf, "normalise": "none"}, state)
    assert out.shape == (40, 3)
    np.testing.assert_allclose(np.cov(out.T), np.eye(3), atol=1e-3)  # whitened on the reference
    with pytest.raises(ValueError, match="at most 6"):
        enc.fit(chunks, {**conf, "whiten": 7})


# --------------------------------------------------------------------------- cross-layer pooling
def _crosslayer_loop(a, b, mean, components):
    """Liu et al.'s pooling written out: every interior location, every channel of layer U."""
    n, c, h, w = a.shape
    out = []
    for i in range(n):
        pooled = np.zeros((b.shape[1], components.shape[1]), dtype=np.float64)
        for y in range(1, h - 1):
            for x in range(1, w - 1):
                local = np.concatenate(
                    [a[i, :, y + dy, x + dx] for dy in (-1, 0, 1) for dx in (-1, 0, 1)]
                )
                f = (local - mean) @ components
                for k in range(b.shape[1]):
                    pooled[k] += b[i, k, y, x] * f
        out.append(pooled.ravel())
    return np.array(out)


def test_crosslayer_equals_a_loop_and_its_pca_is_a_pca_of_reference_local_features():
    rng = np.random.default_rng(3)
    a = rng.random((6, 4, 5, 5), dtype=np.float32)
    b = rng.random((6, 3, 5, 5), dtype=np.float32)
    enc = get_encoder("crosslayer")
    conf = {**enc.default_conf, "pca_dim": 5, "pca_samples": 0}

    def chunks():
        yield [a[:4], b[:4]]
        yield [a[4:], b[4:]]

    state = enc.fit(chunks, conf)
    feats = local_features(a).reshape(-1, 36)
    assert feats.shape == (6 * 9, 36)
    ref = fit_pca([feats], 36, 5)
    np.testing.assert_allclose(state["mean"], feats.mean(axis=0), rtol=1e-5)
    np.testing.assert_allclose(np.abs(state["components"]), np.abs(ref["components"]), atol=1e-4)
    expected_var = np.sort(np.linalg.eigvalsh(np.cov(feats.T)))[::-1][:5]
    np.testing.assert_allclose(state["variance"], expected_var, rtol=1e-3)
    got = enc.encode([a, b], {**conf, "normalise": "none"}, state)
    loop = _crosslayer_loop(a, b, state["mean"], state["components"])
    np.testing.assert_allclose(got, loop, rtol=1e-4, atol=1e-4)
    assert got.shape == (6, 3 * 5)
    normed = enc.encode([a, b], conf, state)
    np.testing.assert_allclose(
        normed, normalise(np.sign(loop) * np.sqrt(np.abs(loop)), "l2"), atol=1e-5
    )
    assert interior(b).shape == (6, 3, 9)
    with pytest.raises(ValueError, match="same spatial size"):
        enc.encode([a, b[:, :, :4, :4]], conf, state)


# --------------------------------------------------------------------------- stages
def _feature_file(path: Path, n=23, seed=4):
    rng = np.random.default_rng(seed)
    with h5py.File(path, "w") as h5:
        h5["conv5"] = rng.random((n, 8, 5, 5), dtype=np.float32)
        h5["conv6"] = rng.random((n, 8, 5, 5), dtype=np.float32)
        h5.attrs.update({"model": "m", "images": json.dumps([f"{i}.png" for i in range(n)])})
    return path


def _stage(name, conf, labels, chunk_size):
    """The conf the plan gives fit_<name> and encode_<name> (vprscale.plan.Plan.encode)."""
    return {
        "encoder": name,
        "type": name,
        "conf": conf,
        "labels": labels,
        "plugin": None,
        "chunk_size": chunk_size,
    }


def test_encode_stage_streams_in_chunks_with_the_same_result(tmp_path):
    feats = _feature_file(tmp_path / "f.h5")
    for name, labels in (("multiscale", ["conv5", "conv6"]), ("crosslayer", ["conv5+conv6"])):
        conf = {**get_encoder(name).default_conf}
        if name == "crosslayer":
            conf["pca_dim"] = 6
        state = None
        if get_encoder(name).fitted(conf):
            state = tmp_path / f"{name}.npz"
            fit_encoder(_stage(name, conf, labels, 5), {"features": feats}, state)
            fit_all = tmp_path / f"{name}_all.npz"
            fit_encoder(_stage(name, conf, labels, 100), {"features": feats}, fit_all)
            for key, value in load_state(state, labels[0]).items():
                np.testing.assert_allclose(value, load_state(fit_all, labels[0])[key], atol=2e-4)
        small, big = tmp_path / f"{name}_3.h5", tmp_path / f"{name}_100.h5"
        encode(_stage(name, conf, labels, 3), {"features": feats, "state": state}, small)
        encode(_stage(name, conf, labels, 100), {"features": feats, "state": state}, big)
        with h5py.File(small) as a, h5py.File(big) as b:
            assert sorted(a) == sorted(labels)
            for label in labels:
                assert a[label].shape[0] == 23
                np.testing.assert_array_equal(a[label][()], b[label][()])
            assert a.attrs["encoder"] == name and json.loads(a.attrs["images"])[0] == "0.png"


def test_encoder_config_errors_name_the_key():
    base = {
        "methods": ["cnn"],
        "models": {"m": {"network": "amosnet"}},
        "cnn": {"layers": None},
    }
    with pytest.raises(ValueError, match=r"encoders\.multiscale.*'size'"):
        encoder_specs({**base, "encoders": {"multiscale": {"size": 3}}})
    with pytest.raises(ValueError, match=r"encoders\.nope: no encoder 'nope'"):
        encoder_specs({**base, "encoders": {"nope": {}}})
    with pytest.raises(ValueError, match=r"encoders\.holistic\.models: 'x'"):
        encoder_specs({**base, "encoders": {"holistic": {"models": ["x"]}}})
    with pytest.raises(ValueError, match=r"encoders\.holistic\.metric"):
        encoder_specs({**base, "encoders": {"holistic": {"metric": "dot"}}})
    with pytest.raises(ValueError, match="add cnn to methods"):
        encoder_specs({**base, "methods": ["sad"], "encoders": {"holistic": {}}})
    specs = encoder_specs({**base, "encoders": {"crosslayer": {}, "multiscale": None}})
    assert specs["crosslayer"].layers == {"m": ["conv5+conv6"]} and specs["crosslayer"].fitted
    assert specs["multiscale"].layers == {"m": ["conv3", "conv4", "conv5", "conv6"]}


def test_encoder_comparison_picks_each_networks_last_conv_layer():
    def row(network, layer, encoder, auc, method="cnn"):
        return {
            "dataset": "d", "reference": "r", "query": "q", "method": method,
            "network": network, "layer": layer, "encoder": encoder, "weights": "w", "auc": auc,
        }  # fmt: skip

    rows = [
        row("amosnet", "conv5", "none", "0.1"),
        row("amosnet", "conv6", "none", "0.2"),
        row("amosnet", "fc7", "none", "0.9"),
        row("amosnet", "conv6", "multiscale", "0.3"),
        row("amosnet", "conv5", "multiscale", "0.8"),
        row("amosnet", "conv5+conv6", "crosslayer", "0.4"),
        row("caffenet", "conv5", "none", "0.5"),
        row("caffenet", "conv4+conv5", "crosslayer", "0.6"),
        row("", "", "", "0.7", method="sad"),
    ]
    encoders, out = encoder_comparison(rows, order=["multiscale", "crosslayer"])
    assert encoders == ["none", "multiscale", "crosslayer"]
    assert [
        (r["network"], r["layer"], r["none"], r["multiscale"], r["crosslayer"]) for r in out
    ] == [
        ("amosnet", "conv6", 0.2, 0.3, 0.4),
        ("caffenet", "conv5", 0.5, "", 0.6),
    ]


# --------------------------------------------------------------------------- the workflow
TOY_ENCODER = '''"""A toy encoder registered from its own file: the mean of each map."""
from vprscale.encoders import normalise, register_encoder


@register_encoder("toy", default_conf={"scale": 1.0, "metric": "cosine"})
def toy(maps, conf, state):
    (x,) = maps
    return normalise(conf["scale"] * x.mean(axis=(2, 3)), "l2")
'''

ENC_CONFIG = {
    "datasets": {
        "tiny": {
            "kind": "synthetic_route",
            "generate": {
                "seed": 3,
                "n_frames": 14,
                "image_size": [64, 48],
                "traverses": {"day": {"condition": "day"}, "night": {"condition": "night"}},
            },
        }
    },
    "models": {
        # two seeds: amosnet_random (seed 1) and amosnet_random_seed5, pooled in the reader tables
        "amosnet_random": {"network": "amosnet", "input_size": 99, "seeds": [1, 5]},
        "caffenet_random": {"network": "caffenet", "input_size": 99},
    },
    "cnn": {"batch_size": 7, "layers": ["conv4", "conv5", "conv6", "fc7"]},
    "encoders": {
        "multiscale": {},
        "holistic": {"pooling": "max"},
        "crosslayer": {"pca_dim": 4},
        "toy": {"plugin": "my_encoders/toy.py", "layers": ["conv5"], "models": ["amosnet_random"]},
    },
    "sequence": {
        "runs": [{"model": "amosnet_random", "layer": "conv5", "encoder": "multiscale"}],
        "conf": {"sequence_length": 4},
    },
    "methods": ["sad", "cnn"],
}


def _tree_hash(folder: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(folder.rglob("*")):
        if p.is_file() and "__pycache__" not in p.parts:
            h.update(str(p.relative_to(folder)).encode() + p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def enc_run(tmp_path_factory):
    """A copy of the workflow, a toy encoder in a file of its own and a config entry for it."""
    root = tmp_path_factory.mktemp("enc")
    workflow = root / "copy" / "workflow"
    shutil.copytree(SNAKEFILE.parent, workflow, ignore=shutil.ignore_patterns("__pycache__"))
    before = _tree_hash(workflow)
    work = root / "work"
    (work / "my_encoders").mkdir(parents=True)
    (work / "my_encoders" / "toy.py").write_text(TOY_ENCODER)
    write_config(work, ENC_CONFIG)
    dag = snakemake(work, "-n", "--quiet", "rules", snakefile=workflow / "Snakefile")
    snakemake(work, snakefile=workflow / "Snakefile")
    return work, dag.stdout + dag.stderr, before == _tree_hash(workflow), workflow / "Snakefile"


def test_a_toy_encoder_of_your_own_reaches_the_dag_and_auc_csv(enc_run):
    work, dag, untouched, _ = enc_run
    assert untouched  # the workflow copy is not edited: a plugin file and a config entry only
    assert "encode_toy" in dag and "encode_multiscale" in dag and "fit_crosslayer" in dag
    rows = read_table(work / "results/tables/auc.csv")
    toy = [r for r in rows if r["encoder"] == "toy"]
    assert [(r["model"], r["network"], r["layer"], r["weights"]) for r in toy] == [
        ("amosnet_random", "amosnet", "conv5", "random-init"),
        ("amosnet_random_seed5", "amosnet", "conv5", "random-init"),  # the encoder's models too
    ]
    assert 0.0 <= float(toy[0]["auc"]) <= 1.0


def test_a_control_of_two_seeds_is_two_sets_of_rows_and_one_pooled_column(enc_run):
    from vprscale.eval.pivot import _fmt, pivot

    work, _, _, _ = enc_run
    rows = [r for r in read_table(work / "results/tables/tiny.csv") if r["method"] == "cnn"]
    by_model = {}
    for r in rows:
        by_model.setdefault(r["model"], {})[(r["layer"], r["encoder"])] = float(r["auc"])
    assert set(by_model) == {"amosnet_random", "amosnet_random_seed5", "caffenet_random"}
    one, other = by_model["amosnet_random"], by_model["amosnet_random_seed5"]
    assert set(one) == set(other)  # the same rows ...
    with (
        h5py.File(work / "results/features/tiny/day/amosnet_random.h5") as a,
        h5py.File(work / "results/features/tiny/day/amosnet_random_seed5.h5") as b,
    ):
        assert not np.array_equal(a["conv5"][...], b["conv5"][...])  # ... of other weights
    ms = pivot(rows)[("day", "night")]["encoders"]["multiscale"]
    pooled = ("amosnet", "random-init", "amosnet: 2 controls")
    assert pooled in ms["columns"]
    low, high = sorted((one[("conv5", "multiscale")], other[("conv5", "multiscale")]))
    cell = ms["cells"][("conv5", pooled)]
    assert cell[1:3] == pytest.approx([low, high], abs=5e-5) and cell[4] == 2
    assert _fmt(*cell).endswith(", n=2)")
    page = (work / "results/tables/layers/tiny.md").read_text()
    assert "amosnet: 2 controls (random)" in page


def test_encoder_rows_for_every_conv_layer_and_network(enc_run):
    work, _, _, _ = enc_run
    rows = [r for r in read_table(work / "results/tables/auc.csv") if r["method"] == "cnn"]
    got = {(r["network"], r["layer"], r["encoder"]) for r in rows}
    for enc in ("multiscale", "holistic"):
        for layer in ("conv4", "conv5", "conv6"):
            assert ("amosnet", layer, enc) in got
        assert ("caffenet", "conv5", enc) in got and ("caffenet", "conv6", enc) not in got
    assert ("amosnet", "conv5+conv6", "crosslayer") in got
    assert ("caffenet", "conv4+conv5", "crosslayer") in got
    with h5py.File(work / "results/descriptors/tiny/night/amosnet_random/multiscale.h5") as h5:
        assert h5["conv5"].shape == (14, 256 * 30)


def test_the_crosslayer_pca_is_fitted_on_the_reference_traverse(enc_run):
    work, _, _, _ = enc_run
    with np.load(work / "results/encoders/tiny/day/amosnet_random/crosslayer.npz") as data:
        meta = json.loads(str(data["meta"]))
    assert meta["fitted_on"] == "results/features/tiny/day/amosnet_random.h5"
    query = work / "results/descriptors/tiny/night/amosnet_random/crosslayer/day.h5"
    with h5py.File(query) as h5:
        assert h5.attrs["fitted_on"] == "results/encoders/tiny/day/amosnet_random/crosslayer.npz"


def test_sequence_rows_and_the_encoder_comparison(enc_run):
    work, _, _, _ = enc_run
    rows = read_table(work / "results/tables/auc.csv")
    seq = [r for r in rows if r["method"] == "cnn+seq"]
    assert [(r["network"], r["layer"], r["encoder"]) for r in seq] == [
        ("amosnet", "conv5", "multiscale")
    ]
    table = read_table(work / "results/tables/encoders/tiny.csv")
    assert {(r["network"], r["layer"]) for r in table} == {
        ("amosnet", "conv6"),
        ("caffenet", "conv5"),
    }
    order = list(yaml.safe_load((work / "config.yaml").read_text())["encoders"])
    columns = list(table[0])
    assert columns[7:12] == ["none", *order]  # the config's order, then each one's interval
    assert columns[12:14] == ["none_ci_low", "none_ci_high"]
    assert (
        float(table[0]["none_ci_low"]) <= float(table[0]["none"]) <= float(table[0]["none_ci_high"])
    )
    assert (work / "results/figures/tiny/encoders.png").stat().st_size > 0
    # one row per model: amosnet_random, its second seed and caffenet_random
    assert [r["model"] for r in table] == [
        "amosnet_random",
        "amosnet_random_seed5",
        "caffenet_random",
    ]
    assert (work / "results/tables/encoders/tiny.md").read_text().count("\n| day |") == 3


def test_a_changed_encoder_conf_reruns_that_encoder_only(enc_run):
    work, _, _, snakefile = enc_run
    config = yaml.safe_load((work / "config.yaml").read_text())
    config["encoders"]["holistic"]["pooling"] = "sum"
    write_config(work, config)
    try:
        out = snakemake(work, "-n", "--quiet", "rules", snakefile=snakefile)
        text = out.stdout + out.stderr
        assert "encode_holistic" in text and "match_cnn" in text
        for rule in ("extract_features", "encode_multiscale", "fit_crosslayer", "encode_toy"):
            assert rule not in text, rule
    finally:
        write_config(work, ENC_CONFIG)


def test_a_damaged_feature_file_names_itself(tmp_path):
    """Issue 13.7: a truncated feature file gave h5py's error naming no file."""
    from vprscale.encoders.encode import FeatureChunks
    from vprscale.match.cnn import read_layer

    feats = _feature_file(tmp_path / "f.h5")
    data = feats.read_bytes()
    feats.write_bytes(data[: len(data) // 2])
    for read in (lambda: read_layer(feats, "conv5"), lambda: FeatureChunks(feats, ["conv5"], 4)):
        with pytest.raises(OSError, match=r"f\.h5: cannot read this feature file .* --force "):
            read()
