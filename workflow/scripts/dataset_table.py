"""One dataset's AUC table as CSV, Markdown and HTML (vprscale.eval.tables.dataset_table_stage)."""

from vprscale.eval.tables import dataset_table_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
run_logged(
    sm.log[0],
    dataset_table_stage,
    list(sm.input),
    sm.wildcards.dataset,
    sm.params.recall_ks,
    sm.output.table,
    sm.output.markdown,
    sm.output.html,
)
