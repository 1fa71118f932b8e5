"""Evaluate every layer of one model on one pair (vprscale.eval.evaluate.evaluate_many_stage)."""

from vprscale.eval.evaluate import evaluate_many_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
w = sm.wildcards
run_logged(
    sm.log[0],
    evaluate_many_stage,
    sm.config,
    w.dataset,
    w.reference,
    w.query,
    "cnn",
    list(sm.input.matches),
    sm.input.ground_truth,
    list(sm.output),
    sm.params.labels,
)
