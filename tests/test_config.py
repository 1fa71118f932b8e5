import copy
from pathlib import Path

import pytest
import yaml

from vprscale.config import ConfigError, validate_config

REPO = Path(__file__).resolve().parents[1]


def default_config() -> dict:
    with open(REPO / "config" / "config.yaml") as fh:
        return yaml.safe_load(fh)


def test_default_config_validates_and_fills_defaults():
    config = default_config()
    del config["matching"]
    validate_config(config)
    assert config["matching"] == {"mode": "full", "k": 100, "chunk_size": 1024}
    assert config["datasets"]["synthetic"]["root"] is None
    # defaults are copies: filling a second config must not share the first one's dicts
    other = default_config()
    del other["matching"]
    validate_config(other)
    other["matching"]["k"] = 5
    assert config["matching"]["k"] == 100


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda c: c.update(colour="blue"), r"'<top level>': unknown key\(s\) 'colour'"),
        (
            lambda c: c["seqslam"].update(sequence_lenght=10),
            r"'seqslam': unknown key\(s\) 'sequence_lenght'",
        ),
        (
            lambda c: c["seqslam"].update(patch_size="8"),
            r"'seqslam.patch_size': '8' is not of type 'integer'",
        ),
        (
            lambda c: c["datasets"]["synthetic"].update(kind="nordlund"),
            r"'datasets.synthetic.kind': 'nordlund' is not one of",
        ),
        (
            lambda c: c.update(methods=["seqslam", "netvlad"]),
            r"'methods\[1\]': 'netvlad' is not one of",
        ),
        (lambda c: c["matching"].update(mode="approx"), r"'matching.mode'"),
        (
            lambda c: c["datasets"]["synthetic"]["ground_truth"].update(tolerance=-1),
            r"'datasets.synthetic.ground_truth.tolerance': -1 is less than the minimum of 0",
        ),
        (lambda c: c["seqslam"].update(match_window=9), r"'seqslam'.*match_window"),
    ],
)
def test_schema_errors_name_the_key(mutate, message):
    config = default_config()
    mutate(config)
    with pytest.raises(ConfigError, match=message):
        validate_config(config)


def test_semantic_errors_name_the_key(tmp_path):
    config = default_config()
    config["datasets"]["gp"] = {"kind": "gardens_point", "root": str(tmp_path / "nowhere")}
    with pytest.raises(ConfigError, match=r"datasets.gp.root: folder .*nowhere.* does not exist"):
        validate_config(config)

    config = default_config()
    config["datasets"]["nl"] = {"kind": "nordland"}
    with pytest.raises(
        ConfigError, match=r"datasets.nl.root is required: nordland has no public download"
    ):
        validate_config(config)

    config = default_config()
    config["datasets"]["gp"] = {
        "kind": "gardens_point",
        "root": str(tmp_path),
        "pairs": [{"reference": "day_left", "query": "night_left"}],
    }
    with pytest.raises(
        ConfigError, match=r"datasets.gp.pairs\[0\].query: unknown traverse 'night_left'"
    ):
        validate_config(config)

    config = default_config()
    config["datasets"]["synthetic"]["generate"]["n_frame"] = 10
    with pytest.raises(ConfigError, match=r"datasets.synthetic.generate.*n_frame"):
        validate_config(config)

    config = default_config()
    config["datasets"]["mine"] = {"kind": "folder", "root": str(tmp_path)}
    with pytest.raises(ConfigError, match=r"datasets.mine.traverses is required"):
        validate_config(config)


def test_downloadable_dataset_needs_no_root():
    config = default_config()
    config["datasets"] = {"gp": {"kind": "gardens_point"}}
    validate_config(copy.deepcopy(config))


@pytest.mark.parametrize("name", sorted(p.name for p in (REPO / "config").glob("*.yaml")))
def test_every_shipped_config_resolves(name, monkeypatch):
    """Each config/*.yaml resolves to a plan (the checks a DAG build runs), so that an example
    config cannot rot; one that reads ../shared/data needs it beside the repository."""
    from vprscale.plan import resolve

    text = (REPO / "config" / name).read_text()
    if "../shared/data" in text and not (REPO.parent / "shared" / "data").is_dir():
        pytest.skip("needs ../shared/data beside the repository")
    monkeypatch.chdir(REPO)
    if name == "paper.yaml":  # its local copies are placeholders until set (data/...): the plan
        # names them all; tests/test_profiles.py resolves it over a fake layout of them
        with pytest.raises(ConfigError, match=r"3 local folders are missing(.|\n)*webcams.sped"):
            resolve(yaml.safe_load(text))
        return
    config = yaml.safe_load(text)
    if text.startswith("# Overlay"):  # used beside another config: resolved over the default
        from snakemake.utils import update_config

        overlay, config = config, yaml.safe_load((REPO / "config" / "config.yaml").read_text())
        update_config(config, overlay)
    plan = resolve(config)
    assert plan.pairs
