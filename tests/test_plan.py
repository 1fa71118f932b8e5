"""The plan (vprscale.plan) and the layout it gives the workflow: one conf per rule, scripts that
read nothing but it, and rule, script and stage function sharing one name."""

import ast
import copy
import importlib
import inspect
import re
from pathlib import Path

import pytest
import yaml

from vprscale.baselines.seqslam import merge_conf as merge_seqslam_conf
from vprscale.config import ConfigError
from vprscale.plan import resolve

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = REPO / "workflow" / "scripts"
RULES = REPO / "workflow" / "rules"
# generated rules (one per encoder or per cnn row group) and the script they share
GENERATED = {
    r"fit_\{name\}": "fit_encoder",
    r"encode_\{name\}": "encode",
    r"match_cnn_\{group\}": "match_cnn",
    r"evaluate_cnn_\{group\}": "evaluate_cnn",
}
README_NAMES = {
    r"fit_\{name\}": "fit_<encoder>",
    r"encode_\{name\}": "encode_<encoder>",
    r"match_cnn_\{group\}": "match_cnn_<group>",
    r"evaluate_cnn_\{group\}": "evaluate_cnn_<group>",
}


def default_config() -> dict:
    with open(REPO / "config" / "config.yaml") as fh:
        return yaml.safe_load(fh)


@pytest.fixture(scope="module")
def plan():
    return resolve(default_config())


def _script_stage(path: Path) -> str:
    """``module.function`` that a script hands to run_rule; asserts it does nothing else."""
    tree = ast.parse(path.read_text())
    imports = {
        alias.asname or alias.name: node.module
        for node in tree.body
        if isinstance(node, ast.ImportFrom)
        for alias in node.names
    }
    calls = [
        node.value
        for node in tree.body
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Call)
    ]
    assert len(calls) == 1, f"{path.name}: one statement, run_rule(snakemake, <stage>)"
    call = calls[0]
    assert isinstance(call.func, ast.Name) and call.func.id == "run_rule", path.name
    assert [a.id for a in call.args][0] == "snakemake", path.name
    stage = call.args[1].id
    return f"{imports[stage]}.{stage}"


RUN_STAGE = r'run_stage\(\s*"([\w.]+)",\s*input,\s*output,\s*params,\s*log,\s*threads,?\s*\)'


def rule_stages() -> dict[str, tuple[str, str, str]]:
    """Every rule that runs a stage: name -> (rule file, how: its script's path or ``run_stage``,
    the stage function's ``module.function``), from the rule files' text."""
    found = {}
    for smk in sorted(RULES.glob("*.smk")):
        text = smk.read_text()
        names = re.findall(r"^rule (\w+):|^\s+rule:\n\s+name:\n\s+f\"([^\"]+)\"", text, re.M)
        runs = re.findall(r'"\.\./(scripts/\w+\.py)"|' + RUN_STAGE, text)
        names = [a or b for a, b in names if not (a or "").endswith("_all")]
        names = [n for n in names if n not in ("tables", "figures")]
        for name, (script, target) in zip(names, runs, strict=True):
            how = script or "run_stage"
            found[name] = (smk.name, how, target or _script_stage(REPO / "workflow" / script))
    return found


def test_no_script_reads_the_workflow_config():
    scripts = sorted(SCRIPTS.glob("*.py"))
    assert len(scripts) > 5
    for path in scripts:
        text = path.read_text()
        assert not re.search(r"\.config\b", text), f"{path.name} reads snakemake.config"
        assert "params." not in text and "wildcards" not in text, path.name


def test_every_rule_runs_the_stage_function_of_its_name():
    stages = rule_stages()
    assert len(stages) > 40
    for name, (smk, how, target) in stages.items():
        module, _, stage = target.rpartition(".")
        pattern = next((p for p in GENERATED if re.fullmatch(p, name)), None)
        expected = GENERATED[pattern] if pattern else name
        assert stage == expected, f"{smk}: rule {name} runs {target}"
        if how != "run_stage":
            assert how == f"scripts/{stage}.py", f"{smk}: rule {name} runs {how}"
        func = getattr(importlib.import_module(module), stage)
        params = list(inspect.signature(func).parameters)
        assert params[:3] == ["conf", "inputs", "output"], f"{target}{params}"
        assert set(params[3:]) <= {"threads"}, f"{target}{params}"
    used = {how for _, how, _ in stages.values()}
    assert {f"scripts/{p.name}" for p in SCRIPTS.glob("*.py")} <= used, "a script no rule runs"


def test_the_stages_that_change_process_state_keep_a_process_of_their_own():
    """Training and initialisation (torch's global RNG), the BoW verification
    (threadpool_limits), the generators (fork, process pools) and the downloads run as scripts;
    everything else runs in-process. Feature extraction and the two figures that run networks
    run in-process although they set torch's thread count: each sets its rule's threads, 2 for
    all three, and no other in-process stage uses torch."""
    own = {n for n, (_, how, _) in rule_stages().items() if how != "run_stage"}
    assert own == {
        "download_dataset",
        "download_weights",
        "generate_fractals",
        "generate_route_benchmark",
        "generate_webcams",
        "init_model",
        "train_model",
        "verify_bow",
    }
    torch_stages = ("deep.extract.extract_features", "eval.internals.network_figure")
    torch_stages += ("eval.heatmaps.heatmap_figure",)
    allowed = {f"vprscale.{t}": {"set_num_threads"} for t in torch_stages}
    for _, how, target in rule_stages().values():
        if how == "run_stage":
            source = inspect.getsource(importlib.import_module(target.rpartition(".")[0]))
            for banned in ("pyplot", "set_num_threads", "threadpool_limits", "manual_seed"):
                if banned not in allowed.get(target, ()):
                    assert banned not in source, f"in-process stage {target}: module uses {banned}"


def test_each_rule_conf_holds_what_its_stage_reads(plan):
    seqslam = merge_seqslam_conf({**plan.config["seqslam"], "chunk_size": 1024})
    assert plan.seqslam == seqslam
    assert plan.seqslam_preprocess() == {k: seqslam[k] for k in ("image_size", "patch_size")}
    assert plan.sad_difference() == {"chunk_size": plan.config["matching"]["chunk_size"]}
    train = plan.train_model("amosnet")
    assert train["model"] == plan.init_model("amosnet")
    assert train["model"]["weights"] == "trained:synthetic_amos"
    assert train["train"]["iterations"] == plan.config["train"]["iterations"]
    extract = plan.extract_features("amosnet")
    assert extract["layers"][:2] == ["conv3", "conv4"] and extract["weights"]
    cnn = plan.match_cnn("amosnet")
    assert len(cnn["rows"]) == len(plan.model_rows["amosnet"])
    assert cnn["rows"][0] == {"layer": "conv3", "encoder": "none", "metric": "cosine"}
    labels = plan.evaluate_cnn("synthetic", "day", "night", "amosnet")["labels"]
    assert [r["layer"] for r in labels] == [layer for layer, _ in plan.model_rows["amosnet"]]
    assert labels[0]["method"] == "cnn" and labels[0]["query"] == "night"
    assert plan.evaluate("synthetic", "day", "night", "sad")["labels"]["method"] == "sad"
    with pytest.raises(ValueError, match="bow.vocabulary_size is 1000"):
        plan.bow_vocabulary("5")


def test_encoder_entries_name_their_type():
    config = default_config()
    config["encoders"] = {
        "multiscale": {},
        "ms_vprbench": {"type": "multiscale", "cells": "vprbench", "layers": ["conv5"]},
    }
    config["sequence"] = {}
    plan = resolve(config)
    a, b = plan.encoders["multiscale"], plan.encoders["ms_vprbench"]
    assert a.type == b.type == "multiscale" and a.encoder is b.encoder
    assert b.conf["cells"] == "vprbench" and a.conf["cells"] != "vprbench"
    assert b.layers["amosnet"] == ["conv5"]
    assert plan.encode("ms_vprbench", "amosnet")["type"] == "multiscale"
    assert "ms_vprbench" in plan.encoder_names
    bad = copy.deepcopy(config)
    bad["encoders"] = {"mine": {"type": "pyramid"}}
    with pytest.raises(ConfigError, match=r"encoders\.mine\.type"):
        resolve(bad)


def test_resolve_names_the_key_of_a_bad_config():
    config = default_config()
    config["sequence"]["runs"][0]["layer"] = "conv9"
    with pytest.raises(ConfigError, match=r"sequence\.runs\[0\]"):
        resolve(config)
    config = default_config()
    config["datasets"]["auc"] = config["datasets"].pop("synthetic")
    with pytest.raises(ConfigError, match="dataset name 'auc' is reserved"):
        resolve(config)
    config = default_config()
    config["datasets"]["scaling"] = config["datasets"].pop("synthetic")
    with pytest.raises(ConfigError, match="dataset name 'scaling' is reserved.*scaling study"):
        resolve(config)


def test_the_merge_reads_dataset_tables_only(tmp_path, monkeypatch):
    """auc.csv merges this config's dataset tables and those other configs left, never itself
    or the scaling study's table (which reads auc.csv: merging it failed every later run of a
    config with scaling:, "not a dataset table")."""
    monkeypatch.chdir(tmp_path)
    tables = tmp_path / "results" / "tables"
    tables.mkdir(parents=True)
    for name in ("auc", "scaling", "gardens_point", ".hidden"):
        (tables / f"{name}.csv").write_text("x\n")
    plan = resolve(default_config())
    assert plan.merged_tables() == [
        "results/tables/synthetic.csv",
        "results/tables/gardens_point.csv",
    ]


def test_readme_lists_every_rule_how_it_runs_and_its_function():
    readme = (REPO / "README.md").read_text()
    rows = re.findall(
        r"^\| `(\w+\.smk)` \| `([\w<>]+)` \| `([\w/.]+)` \| `([\w.]+)` \|$", readme, re.M
    )
    listed = {rule: (smk, how, func) for smk, rule, how, func in rows}
    shown = {}  # the README's name of each rule: fit_<encoder> for the generated fit_{name}
    for name, row in rule_stages().items():
        pattern = next((p for p in GENERATED if re.fullmatch(p, name)), None)
        shown[README_NAMES[pattern] if pattern else name] = row
    assert listed == shown


@pytest.mark.parametrize(
    ("section", "value", "message"),
    [
        ("train", {"iteration": 3}, r"config key train: unknown train config key\(s\) 'iteration'"),
        ("train", {"iterations": 0}, r"config key train: train.iterations must be at least 1"),
        ("train", {"batch_size": -1}, r"train.batch_size must be at least 1, got -1"),
        ("train", {"lr": "fast"}, r"train.lr must be a number, got 'fast'"),
        ("train", {"iterations:20": None}, r"unknown train config key\(s\) 'iterations:20'"),
        ("curate", {"min_image": 3}, r"config key curate: unknown curation config key\(s\)"),
        ("curate", {"size": 0}, r"config key curate: size must be at least 8, got 0"),
        ("models", {"iterations": 0}, r"config key models.amosnet.train: train.iterations"),
        ("webcams", {"month": []}, r"config key webcams.synthetic_amos.curate: unknown curation"),
        ("bow", {"vocabulary_size": 5000, "max_descriptors": 100}, r"max_descriptors 100 is sm"),
    ],
)
def test_train_and_curate_settings_fail_before_the_first_job(section, value, message):
    """Issue 13.6: these were checked only inside the job, after Snakemake had deleted the
    model.pt or store.json it was to replace."""
    config = default_config()
    if section == "models":
        config["models"]["amosnet"]["train"] = value
    elif section == "webcams":
        config["webcams"]["synthetic_amos"]["curate"] = value
    else:
        config[section] = value
    with pytest.raises(ConfigError, match=message):
        resolve(config)


def test_an_archive_curates_with_its_own_keys_over_curate(plan, tmp_path):
    """webcams.<a>.curate: a real archive of every month beside the SPED-like synthetic one of
    February and August; an archive without it keeps exactly the curate job's params it had."""
    real = tmp_path / "webcams"
    for camera in ("a", "b"):
        (real / camera).mkdir(parents=True)
        (real / camera / "20150301_120000.jpg").write_bytes(b"not read by the plan")
    config = default_config()
    config["webcams"]["real"] = {
        "kind": "amos",
        "root": str(real),
        "curate": {"months": [], "min_images": 3},
    }
    both = resolve(config)
    assert both.curate("real")["curate"]["months"] == []
    assert both.curate("real")["curate"]["min_images"] == 3
    assert both.curate("real")["curate"]["size"] == plan.curate_conf["size"]  # from curate:
    assert both.curate("synthetic_amos") == plan.curate("synthetic_amos")
    assert plan.curate("synthetic_amos")["curate"]["months"] == ["2014-02", "2014-08"]


@pytest.mark.parametrize(
    ("encoders", "message"),
    [
        ({"multiscale": {"levels": [0]}}, r"encoders\.multiscale: levels\[0\] must be an integer"),
        ({"multiscale": {"levels": "abc"}}, r"encoders\.multiscale: levels must be a non-empty"),
        ({"multiscale": {"cells": "grid"}}, r"encoders\.multiscale: cells must be one of"),
        ({"holistic": {"whiten": -3}}, r"encoders\.holistic: whiten must be an integer >= 0"),
        ({"holistic": {"whiten": 300}}, r"whiten 300 is more than 256, the 256 channels"),
        ({"crosslayer": {"pca_dim": 100000}}, r"pca_dim 100000 is more than 3456"),
        ({"ms": {"type": "multiscale", "normalise": "l3"}}, r"encoders\.ms: normalise must be"),
    ],
)
def test_encoder_settings_fail_before_the_first_job(encoders, message):
    """Issue 13.6: encoder settings that cannot run were found inside the encode jobs."""
    config = default_config()
    config["encoders"], config["sequence"] = encoders, {}
    with pytest.raises(ConfigError, match=message):
        resolve(config)


def test_a_control_with_seeds_is_one_model_per_seed():
    config = default_config()
    config["models"]["amosnet_random"]["seeds"] = [0, 3, 7]
    config["cnn"]["models"] = ["amosnet", "amosnet_random"]
    config["sequence"]["runs"] = config["sequence"]["runs"][:1]  # amosnet's
    plan = resolve(config)
    names = ["amosnet_random", "amosnet_random_seed3", "amosnet_random_seed7"]
    assert plan.cnn_models == ["amosnet", *names]
    assert [plan.models[m].seed for m in names] == [0, 3, 7]
    assert {plan.weights[m] for m in names} == {"random-init"}
    assert {plan.models[m].network for m in names} == {"amosnet"}
    assert plan.model_rows["amosnet_random_seed7"] == plan.model_rows["amosnet_random"]
    # the first seed's model is the control it was: seeds [0] is the default config's
    one = default_config()
    one["models"]["amosnet_random"]["seeds"] = [0]
    base = resolve(default_config())
    assert resolve(one).models["amosnet_random"] == base.models["amosnet_random"]
    assert resolve(one).cnn_models == base.cnn_models


@pytest.mark.parametrize(
    ("model", "seeds", "message"),
    [
        ("amosnet", [0, 1], "models.amosnet.seeds: only a random-init control.*train_on"),
        ("hybridnet_random", [1, 1], "models.hybridnet_random.seeds.*non-unique"),
        ("amosnet_random", [0, 2], "models.amosnet_random.seeds: model 'amosnet_random_seed2' is"),
    ],
)
def test_seeds_fail_before_the_first_job_naming_the_key(model, seeds, message):
    config = default_config()
    config["models"][model]["seeds"] = seeds
    config["models"]["amosnet_random_seed2"] = {"network": "amosnet"}
    with pytest.raises(ConfigError, match=message):
        resolve(config)


def test_world_batches_need_an_archive_that_says_which_cameras_share_a_street():
    config = default_config()
    config["models"]["amosnet_supcon"] = {
        "network": "amosnet",
        "input_size": 127,
        "init": "kaiming",
        "input_norm": "lcn",
        "train_on": "synthetic_amos",
        "train": {"loss": "supcon", "batch_size": 24, "supcon": {"batch_by": "world"}},
    }
    with pytest.raises(ConfigError, match=r"train.supcon.batch_by \(model amosnet_supcon\).*"
                       r"webcams.synthetic_amos.*cameras_per_world > 1"):  # fmt: skip
        resolve(copy.deepcopy(config))
    config["webcams"]["synthetic_amos"]["generate"]["cameras_per_world"] = 4
    assert resolve(config).train_confs["amosnet_supcon"]["supcon"]["batch_by"] == "world"


def test_extraction_expects_the_meta_that_the_model_rules_write(plan):
    """Every model's expected model-file meta (extract_features refuses another) is what
    init_model and training write for the config's model, so no fresh run trips the check."""
    from vprscale.deep.models import model_conf, model_meta

    for m in plan.models:
        meta = model_meta(model_conf(plan.config, m), 10)
        expect = plan.extract_features(m)["expect"]
        found = {**meta, "input_norm": meta.get("input_norm", "none")}
        assert {k: found[k] for k in expect} == expect, m
