"""Rule curate: vprscale.deep.curate.curate."""

from vprscale.deep.curate import curate
from vprscale.log import run_rule

run_rule(snakemake, curate)  # noqa: F821
