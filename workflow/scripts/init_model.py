"""Rule init_model: vprscale.deep.models.init_model."""

from vprscale.deep.models import init_model
from vprscale.log import run_rule

run_rule(snakemake, init_model)  # noqa: F821
