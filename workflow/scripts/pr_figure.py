"""Precision-recall figure of one traverse pair (vprscale.eval.figures.pr_figure)."""

from vprscale.eval.figures import pr_figure
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
run_logged(sm.log[0], pr_figure, list(sm.input), sm.output[0])
