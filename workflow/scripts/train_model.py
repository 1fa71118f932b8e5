"""Rule train_model: vprscale.deep.train.train_model."""

from vprscale.deep.train import train_model
from vprscale.log import run_rule

run_rule(snakemake, train_model)  # noqa: F821
