"""Rule pivot_table: vprscale.eval.pivot.pivot_table."""

from vprscale.eval.pivot import pivot_table
from vprscale.log import run_rule

run_rule(snakemake, pivot_table)  # noqa: F821
