"""The encoder comparison of one dataset (vprscale.eval.tables.encoder_table_stage)."""

from vprscale.eval.tables import encoder_table_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
run_logged(
    sm.log[0],
    encoder_table_stage,
    sm.input[0],
    sm.wildcards.dataset,
    sm.output.table,
    sm.output.markdown,
    sm.output.figure,
    sm.params.order,
)
