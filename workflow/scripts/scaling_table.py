"""Rule scaling_table: vprscale.deep.scaling.scaling_table."""

from vprscale.deep.scaling import scaling_table
from vprscale.log import run_rule

run_rule(snakemake, scaling_table)  # noqa: F821
