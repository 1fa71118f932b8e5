"""Merge the dataset tables into results/tables/auc.csv (vprscale.eval.tables.merge_tables)."""

from vprscale.eval.tables import merge_tables
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
run_logged(sm.log[0], merge_tables, list(sm.input), sm.output[0])
