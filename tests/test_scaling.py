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
