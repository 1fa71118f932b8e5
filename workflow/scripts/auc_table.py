"""Rule auc_table: vprscale.eval.tables.auc_table."""

from vprscale.eval.tables import auc_table
from vprscale.log import run_rule

run_rule(snakemake, auc_table)  # noqa: F821
