"""The full reproduction (config/paper.yaml) and the profiles that place it (profiles/): the
paper's DAG is complete in a dry run, offline and without data; missing local data is named by
the key to set; the SLURM and workstation profiles' jobs carry their resources; the resource
estimates (vprscale.resources) are what their formulas say."""

from __future__ import annotations

import copy
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import write_images

from vprscale.config import ConfigError
from vprscale.plan import resolve
from vprscale.resources import FLOAT, MB, PROCESS_MB, SLACK, JobResources, network_profile

REPO = Path(__file__).resolve().parents[1]
SNAKEFILE = REPO / "workflow" / "Snakefile"
PAPER = REPO / "config" / "paper.yaml"
SCHEMA = REPO / "workflow" / "schemas" / "config.schema.yaml"
# the keys of paper.yaml whose folders must be local copies
LOCAL_KEYS = ("datasets.nordland.root", "datasets.eynsham.root", "webcams.sped.root")
# every stage of the paper's DAG, by rule (the generated ones by their configured names)
STAGES = {
    "download_dataset": 2,  # Gardens Point, St Lucia
    "download_weights": 2,  # CaffeNet, Places205-AlexNet
    "curate": 1,  # SPED from AMOS
    "init_model": 5,  # caffenet, placenet and the three random-init controls
    "train_model": 2,  # amosnet, hybridnet
    "index_traverse": 9,
    "ground_truth": 6,
    "extract_features": 63,  # 7 models x 9 traverses
    "encode_multiscale": 63,
    "encode_holistic": 63,
    "fit_crosslayer": 35,  # 7 models x 5 reference traverses
    "encode_crosslayer": 77,
    "match_cnn_amosnet_hybridnet": 24,
    "match_cnn_caffenet_placenet": 18,
    "evaluate_cnn_amosnet_hybridnet": 24,
    "evaluate_cnn_caffenet_placenet": 18,
    "match_sequence": 24,
    "evaluate_sequence": 24,
    "openseqslam_preprocess": 9,
    "openseqslam_difference": 6,
    "match_seqslam": 6,
    "seqslam_preprocess": 9,
    "sad_difference": 6,
    "match_sad": 6,
    "match_seqslam_improved": 6,
    "sift_features": 9,
    "bow_vocabulary": 5,
    "bow_encode": 11,
    "match_bow": 6,
    "verify_bow": 6,
    "evaluate": 30,  # 6 pairs x 5 pixel methods
    "dataset_table": 4,
    "auc_table": 1,
    "encoder_table": 4,
    "pr_figure": 6,
    "layer_figure": 4,
    "pivot_table": 4,
    "summary": 4,
    "similarity_figure": 6,
    "network_figure": 7,
    "heatmap_figure": 6,
    "report_landing": 4,  # the report's page of each dataset
}


def fake_local_data(root: Path) -> dict[str, str]:
    """A tiny stand-in for the local copies paper.yaml needs (Nordland, Eynsham, AMOS) in their
    layouts; returns config key -> folder."""
    nordland, eynsham, amos = root / "nordland", root / "eynsham", root / "amos"
    for season in ("summer", "winter"):
        write_images(nordland / season, 3, name="images-{:05d}")
    for loop in ("loop1", "loop2"):
        write_images(eynsham / loop, 3, suffix=".jpg")
        (eynsham / loop / "positions.csv").write_text("x_m,y_m\n0,0\n100,0\n200,0\n")
    write_images(amos / "00000042", 2, suffix=".jpg", name="2014020{}_120000")
    write_images(amos / "00000043", 2, suffix=".jpg", name="2014080{}_120000")
    return dict(zip(LOCAL_KEYS, map(str, (nordland, eynsham, amos)), strict=True))


def overrides(roots: dict[str, str]) -> list[str]:
    """--config values pointing paper.yaml's local keys at ``roots`` (merged into the file's)."""
    return [
        f"datasets={{nordland: {{root: {roots[LOCAL_KEYS[0]]}}}, "
        f"eynsham: {{root: {roots[LOCAL_KEYS[1]]}}}}}",
        f"webcams={{sped: {{root: {roots[LOCAL_KEYS[2]]}}}}}",
    ]


def paper_config(roots: dict[str, str]) -> dict:
    config = yaml.safe_load(PAPER.read_text())
    config["datasets"]["nordland"]["root"] = roots[LOCAL_KEYS[0]]
    config["datasets"]["eynsham"]["root"] = roots[LOCAL_KEYS[1]]
    config["webcams"]["sped"]["root"] = roots[LOCAL_KEYS[2]]
    return config


def dry_run(workdir: Path, *args: str, roots=None, check=True) -> subprocess.CompletedProcess:
    """``snakemake -n`` of paper.yaml in ``workdir`` (its results/ and resources/ stay empty)."""
    cmd = [sys.executable, "-m", "snakemake", "-s", str(SNAKEFILE), "--directory", str(workdir)]
    cmd += ["-n", "--configfile", str(PAPER), *args]
    if roots:
        cmd += ["--config", *overrides(roots)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=workdir)
    if check and proc.returncode != 0:
        raise AssertionError(f"dry run failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


def job_counts(output: str) -> dict[str, int]:
    """The dry run's job table: rule -> count."""
    table = output.split("Job stats:", 1)[1]
    return {
        m.group(1): int(m.group(2))
        for m in re.finditer(r"^(\w+)\s+(\d+)$", table, re.M)
        if m.group(1) != "total"
    }


def jobs(output: str) -> list[dict]:
    """Each job block of a dry run: rule, wildcards, threads and resources (name -> value)."""
    found = []
    for block in re.split(r"^\[.*\]\n(?=rule )", output, flags=re.M)[1:]:
        rule = re.match(r"rule (\w+):", block).group(1)
        wildcards = re.search(r"^\s+wildcards: (.*)$", block, re.M)
        threads = re.search(r"^\s+threads: (\d+)$", block, re.M)
        resources = re.search(r"^\s+resources: (.*)$", block, re.M)
        found.append(
            {
                "rule": rule,
                "wildcards": dict(
                    kv.split("=", 1) for kv in (wildcards.group(1).split(", ") if wildcards else [])
                ),
                "threads": int(threads.group(1)) if threads else 1,
                "resources": dict(
                    kv.split("=", 1) for kv in (resources.group(1).split(", ") if resources else [])
                ),
            }
        )
    return found


@pytest.fixture(scope="module")
def local_roots(tmp_path_factory) -> dict[str, str]:
    return fake_local_data(tmp_path_factory.mktemp("local_data"))


@pytest.fixture(scope="module")
def paper_plan(local_roots):
    return resolve(paper_config(local_roots), SCHEMA)


# ---- config/paper.yaml -------------------------------------------------------------------------
def test_paper_config_is_the_papers_experiment(paper_plan):
    """The paper's settings (Section III, IV): SPED curation, the schedule at 227, the four
    networks with the two random-init controls, every layer, encoder and method."""
    plan = paper_plan
    assert {d["kind"] for d in plan.datasets.values()} == {
        "gardens_point",
        "st_lucia",
        "nordland",
        "eynsham",
    }
    assert plan.downloaded_datasets() == ["gardens_point", "st_lucia"]
    assert plan.curate_conf["months"] == ["2014-02", "2014-08"]
    assert (plan.curate_conf["max_train_per_camera"], plan.curate_conf["max_val_per_camera"]) == (
        500,
        50,
    )
    for model in ("amosnet", "hybridnet"):
        train = plan.train_confs[model]
        got = {k: train[k] for k in ("iterations", "batch_size", "lr", "lr_step", "gamma")}
        assert got == {
            "iterations": 120_000,
            "batch_size": 50,
            "lr": 0.01,
            "lr_step": 60_000,
            "gamma": 0.1,
        }
        assert (train["momentum"], train["weight_decay"], train["select"]) == (0.9, 0.005, "last")
    specs = plan.models
    assert all(s.input_size == 227 and s.init == "caffe" for s in specs.values())
    assert specs["hybridnet"].init_from == "caffenet"
    assert specs["hybridnet"].init_layers == ("conv1", "conv2", "conv3", "conv4", "conv5")
    assert plan.weights["caffenet"] == "caffe:bvlc_reference_caffenet"
    assert plan.weights["placenet"] == "caffe:places205_alexnet"
    assert plan.weights["amosnet"] == "trained:sped"
    for trained, control in (("amosnet", "amosnet_random"), ("hybridnet", "hybridnet_random")):
        assert plan.weights[control] == "random-init"
        assert specs[control].network == specs[trained].network
    assert set(plan.cnn_models) == set(specs)
    assert plan.extract_layers["amosnet"] == ["conv3", "conv4", "conv5", "conv6", "fc7", "fc8"]
    assert plan.extract_layers["caffenet"] == ["conv3", "conv4", "conv5", "fc6", "fc7", "fc8"]
    assert list(plan.encoders) == ["multiscale", "holistic", "crosslayer"]
    assert plan.methods == ["seqslam", "seqslam_improved", "sad", "bow", "bow_verified", "cnn"]


def test_paper_dry_run_lists_every_stage_offline_without_data(tmp_path, local_roots):
    proc = dry_run(tmp_path, roots=local_roots)
    counts = job_counts(proc.stdout)
    missing = {rule for rule in STAGES if rule not in counts}
    assert not missing, f"stages missing from paper.yaml's DAG: {sorted(missing)}"
    assert {rule: counts[rule] for rule in STAGES} == STAGES
    trained = sorted(
        j["wildcards"]["model"] for j in jobs(proc.stdout) if j["rule"] == "train_model"
    )
    assert trained == ["amosnet", "hybridnet"]
    assert not any((tmp_path / d).exists() for d in ("results", "resources")), "a dry run wrote"


def test_paper_dry_run_names_every_local_folder_to_set(tmp_path):
    """paper.yaml's placeholders (data/... under the run directory) do not exist: the dry run
    stops before the first job, naming each key and what it should hold."""
    proc = dry_run(tmp_path, check=False)
    assert proc.returncode != 0
    out = proc.stdout + proc.stderr
    assert "3 local folders are missing" in out
    for key in LOCAL_KEYS:
        assert re.search(rf"config key {re.escape(key)}: folder '[\w/]+' does not exist", out), key
    assert "spring/, summer/, fall/, winter/" in out and "loop1/ and loop2/" in out
    assert "YYYYMMDD_HHMMSS.jpg" in out
    assert "Traceback" not in out


def test_one_missing_folder_is_named_alone(local_roots, tmp_path):
    config = paper_config(local_roots)
    config["datasets"]["eynsham"]["root"] = str(tmp_path / "nowhere")
    with pytest.raises(ConfigError) as err:
        resolve(config, SCHEMA)
    assert str(err.value).startswith("config key datasets.eynsham.root: folder ")
    assert "nowhere' does not exist (expected a local copy of the eynsham dataset" in str(err.value)


# ---- the profiles ------------------------------------------------------------------------------
def test_slurm_profile_jobs_carry_their_resources(tmp_path, local_roots, paper_plan):
    """Each job the SLURM profile would submit has a partition, a runtime and memory; the
    heavy rules their own estimate, train_model its GPU, its GPU partition and 8 threads."""
    profile = REPO / "profiles" / "slurm"
    settings = yaml.safe_load((profile / "config.yaml").read_text())
    assert settings["executor"] == "slurm"
    proc = dry_run(tmp_path, "--profile", str(profile), "--cores", "64", roots=local_roots)
    estimate = JobResources(paper_plan)
    submitted = [j for j in jobs(proc.stdout) if j["rule"] != "all"]
    assert len(submitted) == sum(STAGES.values())
    for job in submitted:
        res = job["resources"]
        assert res.get("slurm_partition") and res.get("runtime") and res.get("mem_mb"), job
    by_rule = {}
    for job in submitted:
        by_rule.setdefault(job["rule"], []).append(job)
    for job in by_rule["train_model"]:
        res = job["resources"]
        assert (res["gpu"], res["slurm_partition"], res["runtime"]) == ("1", "gpu", "1440")
        assert job["threads"] == 8
        assert int(res["mem_mb"]) == estimate.train_model(job["wildcards"]["model"], threads=8)
    for job in by_rule["extract_features"]:
        res = job["resources"]
        assert (res["slurm_partition"], res["runtime"]) == ("cpu", "240")
        assert "gpu" not in res
        assert int(res["mem_mb"]) == estimate.extract_features(job["wildcards"]["model"])
    for job in by_rule["match_cnn_amosnet_hybridnet"]:
        w = job["wildcards"]
        expected = estimate.match_cnn(w["dataset"], w["reference"], w["query"], w["model"])
        assert int(job["resources"]["mem_mb"]) == expected
    for job in by_rule["index_traverse"]:  # no estimate of its own: the profile's default
        assert (job["resources"]["mem_mb"], job["resources"]["runtime"]) == ("4000", "60")
    gpu_rules = {j["rule"] for j in submitted if "gpu" in j["resources"]}
    assert gpu_rules == {"train_model"}


def test_workstation_profile_caps_gpu_and_memory(tmp_path, local_roots):
    profile = REPO / "profiles" / "workstation"
    settings = yaml.safe_load((profile / "config.yaml").read_text())
    caps = dict(r.split("=") for r in settings["resources"])
    assert caps["gpu"] == "1" and int(caps["mem_mb"]) > 0
    proc = dry_run(tmp_path, "--profile", str(profile), roots=local_roots)
    found = jobs(proc.stdout)
    assert all("slurm_partition" not in j["resources"] for j in found)
    for job in found:
        if "mem_mb" in job["resources"]:
            assert int(job["resources"]["mem_mb"]) <= int(caps["mem_mb"]), job
    assert {j["rule"] for j in found if j["resources"].get("gpu") == "1"} == {"train_model"}


# ---- the estimates -----------------------------------------------------------------------------
@pytest.mark.parametrize("network", ["amosnet", "caffenet", "placenet"])
@pytest.mark.parametrize("size", [227, 127])
def test_network_profile_counts_the_parameters_and_shapes_torch_has(network, size):
    import torch

    from vprscale.deep import nets

    prof = network_profile(network, size)
    model = nets.build_network(network, None, size)
    assert prof.params == sum(p.numel() for p in model.parameters())
    layers = nets.network_layers(network)
    with torch.inference_mode():
        feats = nets.extract_features(model.eval(), torch.zeros(1, 3, size, size), layers)
    assert prof.features == {k: v[0].numel() for k, v in feats.items()}


def test_published_alexnet_sizes():
    """CaffeNet at 227: 61.0 M parameters and 0.72 G multiply-adds, as the BVLC model zoo
    and the AlexNet literature count them."""
    prof = network_profile("caffenet", 227)
    assert prof.params == 60_965_224
    assert 0.71e9 < prof.flops / 2 < 0.73e9


def test_matrix_stages_scale_with_the_frames_of_the_pair():
    config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    small = JobResources(resolve(copy.deepcopy(config), SCHEMA))
    config["datasets"]["synthetic"]["generate"]["n_frames"] = 8000
    large = JobResources(resolve(config, SCHEMA))
    assert large.plan.frame_count("synthetic", "night") == 8000
    got = large.match_seqslam("synthetic", "day", "night")
    expected = PROCESS_MB + SLACK * 6 * 8000 * 8000 * FLOAT / MB  # 6 matrices of 8000 x 8000
    assert got == int(-(-expected // 100) * 100) == 2400
    assert got > small.match_seqslam("synthetic", "day", "night")
    # the cnn match of a model holds the reference's widest descriptors (conv3 flattened)
    conv3 = network_profile("amosnet", 127).features["conv3"]
    assert large.match_cnn("synthetic", "day", "night", "amosnet") > (
        PROCESS_MB + 8000 * conv3 * FLOAT / MB
    )


def test_a_training_estimate_grows_with_batch_and_input(paper_plan):
    est = JobResources(paper_plan)
    base = est.train_model("amosnet")
    plan = copy.copy(paper_plan)
    plan.train_confs = {**paper_plan.train_confs}
    plan.train_confs["amosnet"] = {**paper_plan.train_confs["amosnet"], "batch_size": 200}
    assert JobResources(plan).train_model("amosnet") > base
    prof = network_profile("amosnet", 227)
    assert base * MB > 5 * prof.params * FLOAT  # weights, gradients, momentum, copies


def _merged(base: dict, over: dict) -> dict:
    """Snakemake's merge of a later --configfile over an earlier one (nested mappings merged)."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merged(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


@pytest.mark.parametrize(
    "overlay",
    [
        "places_at_scale.yaml",
        "places_at_scale_colour.yaml",
        "places_at_scale_weather.yaml",
        "control_seeds.yaml",
    ],
)
def test_the_default_configs_overlays_dry_run(tmp_path, overlay):
    default, extra = REPO / "config" / "config.yaml", REPO / "config" / overlay
    cmd = [sys.executable, "-m", "snakemake", "-s", str(SNAKEFILE), "--directory", str(tmp_path)]
    cmd += ["-n", "--configfile", str(default), str(extra)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, f"dry run failed:\n{proc.stdout}\n{proc.stderr}"
    assert job_counts(proc.stdout)["train_model"] >= 3
    config = _merged(yaml.safe_load(default.read_text()), yaml.safe_load(extra.read_text()))
    plan = resolve(config)
    for trained, control in (("amosnet", "amosnet_random"), ("hybridnet", "hybridnet_random")):
        # a control has its trained model's front end, so trained-vs-control measures training
        norm = plan.train_model(trained)["model"]["input_norm"]
        assert config["models"][control]["input_norm"] == norm
    if overlay in ("places_at_scale_colour.yaml", "places_at_scale_weather.yaml"):
        assert norm == "lcn_colour"
    if overlay == "places_at_scale_weather.yaml":  # the weather the held-out routes chose
        weather = plan.webcams["synthetic_amos"]["generate"]
        assert (weather["snowy_cameras"], weather["snow_probability"]) == (1.0, 1.0)
        assert weather["fog_probability"] == 0.3


def test_the_real_webcam_finetune_overlay_dry_runs(tmp_path, shared_data):
    """config/finetune_real.yaml over places_at_scale_weather: the weather models fine-tuned on
    ../shared/data/webcams (every month, their own curate keys), every layer but fc8 copied, the
    weights column saying both training sets, and Gardens Point evaluated."""
    run = tmp_path / "run"
    run.mkdir()
    (tmp_path / "shared").symlink_to(shared_data.parent)  # ../shared from the run directory
    files = [REPO / "config" / f for f in ("config.yaml", "places_at_scale_weather.yaml")]
    files.append(REPO / "config" / "finetune_real.yaml")
    cmd = [sys.executable, "-m", "snakemake", "-s", str(SNAKEFILE), "--directory", str(run)]
    cmd += ["-n", "--configfile", *map(str, files)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=run)
    assert proc.returncode == 0, f"dry run failed:\n{proc.stdout}\n{proc.stderr}"
    assert job_counts(proc.stdout)["train_model"] == 5  # fractal, the paper's two, two fine-tunes
    assert job_counts(proc.stdout)["curate"] == 2
    config = {}
    for f in files:
        config = _merged(config, yaml.safe_load(f.read_text()))
    config["webcams"]["real"]["root"] = str(shared_data / "webcams")
    config["datasets"]["gardens_point"]["root"] = str(shared_data / "gardens_point")
    plan = resolve(config)
    assert plan.curate("real")["curate"]["months"] == []
    assert plan.curate("synthetic_amos")["curate"]["months"] == ["2014-02", "2014-08"]
    for tuned, start in (("amosnet_real", "amosnet"), ("hybridnet_real", "hybridnet")):
        model = plan.train_model(tuned)["model"]
        assert model["init_from"] == start and "fc8" not in model["init_layers"]
        assert model["input_norm"] == plan.train_model(start)["model"]["input_norm"]
        assert plan.weights[tuned] == f"{plan.weights[start]}+trained:real"
        assert plan.train_model(tuned)["train"]["select"] == "last"


def test_the_weather_scaling_overlay_retrains_the_recipe_at_its_own_budget(tmp_path):
    """config/scaling_weather.yaml over places_at_scale_weather: 16, 64 and all 256 cameras, each
    trained with amosnet's weather recipe unchanged (6,000 iterations, lcn_colour), the table and
    figure among the targets."""
    files = [
        REPO / "config" / f
        for f in ("config.yaml", "places_at_scale_weather.yaml", "scaling_weather.yaml")
    ]
    cmd = [sys.executable, "-m", "snakemake", "-s", str(SNAKEFILE), "--directory", str(tmp_path)]
    cmd += ["-n", "--configfile", *map(str, files)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, f"dry run failed:\n{proc.stdout}\n{proc.stderr}"
    counts = job_counts(proc.stdout)
    assert counts["train_model"] == 6  # fractal, amosnet, hybridnet and the study's three
    assert counts["subset_store"] == 3 and counts["scaling_table"] == 1
    config = {}
    for f in files:
        config = _merged(config, yaml.safe_load(f.read_text()))
    plan = resolve(config)
    recipe = plan.train_model("amosnet")
    for point in ("amosnet_c16", "amosnet_c64", "amosnet_call"):
        conf = plan.train_model(point)
        assert conf["train"] == recipe["train"] and conf["train"]["iterations"] == 6000
        assert conf["model"]["input_norm"] == "lcn_colour"
    assert {p["cameras"] for p in plan.scaling.values()} == {16, 64, "all"}
