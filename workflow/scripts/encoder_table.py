"""Rule encoder_table: vprscale.eval.tables.encoder_table."""

from vprscale.eval.tables import encoder_table
from vprscale.log import run_rule

run_rule(snakemake, encoder_table)  # noqa: F821
