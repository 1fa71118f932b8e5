"""Rule evaluate_cnn_<group>: vprscale.eval.evaluate.evaluate_cnn."""

from vprscale.eval.evaluate import evaluate_cnn
from vprscale.log import run_rule

run_rule(snakemake, evaluate_cnn)  # noqa: F821
