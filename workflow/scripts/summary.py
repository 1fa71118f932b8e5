"""Rule summary: vprscale.eval.summary.summary."""

from vprscale.eval.summary import summary
from vprscale.log import run_rule

run_rule(snakemake, summary)  # noqa: F821
