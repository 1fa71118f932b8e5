"""Evaluate one match file (vprscale.evaluate.evaluate_stage)."""

from vprscale.evaluate import evaluate_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
w = sm.wildcards
run_logged(
    sm.log[0],
    evaluate_stage,
    sm.config,
    w.dataset,
    w.reference,
    w.query,
    w.method,
    sm.input.matches,
    sm.input.ground_truth,
    sm.output[0],
)
