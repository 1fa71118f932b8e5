"""Rule evaluate_sequence: vprscale.eval.evaluate.evaluate_sequence."""

from vprscale.eval.evaluate import evaluate_sequence
from vprscale.log import run_rule

run_rule(snakemake, evaluate_sequence)  # noqa: F821
