"""Rule download_weights: vprscale.deep.models.download_weights."""

from vprscale.deep.models import download_weights
from vprscale.log import run_rule

run_rule(snakemake, download_weights)  # noqa: F821
