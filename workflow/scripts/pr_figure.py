"""Rule pr_figure: vprscale.eval.figures.pr_figure."""

from vprscale.eval.figures import pr_figure
from vprscale.log import run_rule

run_rule(snakemake, pr_figure)  # noqa: F821
