"""Rule dataset_table: vprscale.eval.tables.dataset_table."""

from vprscale.eval.tables import dataset_table
from vprscale.log import run_rule

run_rule(snakemake, dataset_table)  # noqa: F821
