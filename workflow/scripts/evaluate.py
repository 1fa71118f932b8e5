"""Rule evaluate: vprscale.eval.evaluate.evaluate."""

from vprscale.eval.evaluate import evaluate
from vprscale.log import run_rule

run_rule(snakemake, evaluate)  # noqa: F821
