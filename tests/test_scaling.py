"""The scaling study's config errors (its outputs and the held-out places in the workflow are
checked on tests/test_deep.py's tiny run, whose config has a scaling: section)."""

from __future__ import annotations

import copy

import pytest
from test_deep import TINY_DEEP

from vprscale.config import ConfigError
from vprscale.plan import resolve


def test_scaling_config_errors_name_the_key():
    config = copy.deepcopy(TINY_DEEP)
    config["scaling"]["model"] = "nonet"
    with pytest.raises(ConfigError, match=r"scaling.model: unknown model 'nonet'"):
        resolve(config)
    config = copy.deepcopy(TINY_DEEP)
    config["scaling"]["model"] = "frac_caffenet"
    with pytest.raises(ConfigError, match=r"scaling.model: 'frac_caffenet' is not trained on a we"):
        resolve(config)
    config = copy.deepcopy(TINY_DEEP)
    config["scaling"]["rows"] = [{"layer": "conv5", "encoder": "holistic"}]
    with pytest.raises(ConfigError, match=r"scaling.rows: \(conv5, holistic\) is not a cnn row"):
        resolve(config)
    config = copy.deepcopy(TINY_DEEP)
    config["scaling"]["cameras"] = [2, 2]
    with pytest.raises(ConfigError, match=r"scaling.cameras: repeated counts"):
        resolve(config)


def _write_csv(path, rows):
    import csv

    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    return str(path)


def test_the_table_reads_each_point_against_chance_and_its_control(tmp_path):
    """Hand-made inputs: a 4-camera point at top-1 0.25 on 40 validation images (10 right,
    chance's mean: at chance), a 16-camera point at 0.5 on 160 (80 right against chance's 10),
    and the control's auc on the pair as the table's last line."""
    import csv
    import json

    from vprscale.deep.scaling import above_chance, scaling_table

    points, places, histories, stores = {}, [], [], []
    for model, cameras, n_val, top1 in (("m_c4", 4, 40, 0.25), ("m_call", 16, 160, 0.5)):
        points[model] = {
            "cameras": cameras,
            "weights": f"trained:cams_{model[2:]}",
            "iterations": 100,
            "place_layer": "conv5",
        }
        places.append(
            _write_csv(
                tmp_path / f"{model}_places.csv",
                [
                    {"iteration": it, "layer": "conv5", "condition": "night", "r1": r, "auc": r}
                    for it, r in ((0, 0.1), (100, 0.6 if cameras == 16 else 0.2))
                ],
            )
        )
        histories.append(
            _write_csv(
                tmp_path / f"{model}_history.csv",
                [{"iteration": 50, "val_top1": 0.0}, {"iteration": 100, "val_top1": top1}],
            )
        )
        store = tmp_path / f"{model}_store.json"
        store.write_text(
            json.dumps({"n_classes": cameras, "n_train": 10 * cameras, "n_val": n_val})
        )
        stores.append(str(store))

    def auc_row(dataset, model, weights, auc):
        return {"dataset": dataset, "query": "night", "method": "cnn", "model": model,
                "weights": weights, "layer": "conv5", "encoder": "multiscale", "auc": auc,
                "auc_ci_low": auc - 0.05, "auc_ci_high": auc + 0.05}  # fmt: skip

    table = _write_csv(
        tmp_path / "auc.csv",
        [
            auc_row("syn", "m_c4", "trained:cams_c4", 0.1),
            auc_row("syn", "m_call", "trained:cams_call", 0.4),
            auc_row("syn", "ctrl", "random-init", 0.2),
            auc_row("syn", "ctrl", "trained:other", 0.9),  # not the control's: other weights
            auc_row("syn", "", "random-init", 0.7),  # an old table's row without a model
            # another config's table merged into auc.csv: its control of the same name is not
            # this run's (another front end, say), and neither is a point's row there
            auc_row("other", "ctrl", "random-init", 0.5),
            auc_row("other", "m_c4", "trained:cams_c4", 0.5),
        ],
    )
    out = {k: str(tmp_path / f"scaling.{k}") for k in ("csv", "md")}
    out["figure"] = str(tmp_path / "scaling.png")
    conf = {"points": points, "rows": [{"layer": "conv5", "encoder": "multiscale"}]}
    conf["datasets"] = ["syn"]
    scaling_table(
        conf | {"control": "ctrl"},
        {"places": places, "histories": histories, "stores": stores, "table": table},
        out,
    )
    with open(out["csv"], newline="") as fh:
        rows = list(csv.DictReader(fh))
    key = "syn:night@conv5/multiscale"
    assert [(r["model"], r["role"]) for r in rows] == [
        ("m_c4", "trained"),
        ("m_call", "trained"),
        ("ctrl", "control"),
    ]
    assert [r["above_chance"] for r in rows] == ["False", "True", ""]
    assert [float(r["chance"]) for r in rows[:2]] == [0.25, 0.0625]
    assert [float(r[key]) for r in rows] == [0.1, 0.4, 0.2]
    assert not any(k.startswith("other:") for k in rows[0])  # no stale dataset's column
    assert float(rows[2][f"{key}_low"]) == 0.15 and rows[2]["heldout_night_r1"] == ""
    assert float(rows[1]["heldout_night_r1"]) == 0.6 and float(rows[1]["init_night_r1"]) == 0.1
    md = open(out["md"]).read()
    assert "| m_c4 | 4 | 40 | 100 | 0.250 (0.250, **at chance**) |" in md
    assert "| m_call | 16 | 160 | 100 | 0.500 (0.062) |" in md
    assert "| ctrl (control) | untrained |  | 0 |  |  | 0.200 [0.150, 0.250] |" in md
    assert (tmp_path / "scaling.png").stat().st_size > 1000
    # the binomial test by hand: P(X >= 10 | 40, 1/4) is about 0.56; P(X >= 2 | 40, 1/100) 0.06
    assert above_chance(0.25, 40, 4) is False and above_chance(0.5, 160, 16) is True
    assert above_chance(0.05, 40, 100) is False and above_chance(0.1, 40, 100) is True
    assert above_chance(float("nan"), 40, 4) is None


def test_the_control_is_the_base_models_untrained_twin():
    """scaling_control: random-init, same network, front end and input size; the base model's
    own seed first; None when the run has no such model."""
    from vprscale.plan import scaling_control

    assert scaling_control(resolve(copy.deepcopy(TINY_DEEP)), "hybridnet") is None
    config = copy.deepcopy(TINY_DEEP)
    twin = {"network": "hybridnet", "input_size": 67}
    config["models"] |= {
        "hy_lcn": twin | {"input_norm": "lcn"},  # another front end: not a control of it
        "hy_size": twin | {"input_size": 99},
        "hy_s3": twin | {"seed": 3},
        "hy_s0": twin | {"seed": 0},
    }
    assert scaling_control(resolve(copy.deepcopy(config)), "hybridnet") == "hy_s0"
    del config["models"]["hy_s0"]  # (resolve fills a config in place: resolve a copy)
    assert scaling_control(resolve(config), "hybridnet") == "hy_s3"
