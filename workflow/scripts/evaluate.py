"""Evaluate one match file (vprscale.eval.evaluate.evaluate_stage); cnn rules pass their labels."""

from vprscale.eval.evaluate import evaluate_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
w = dict(sm.wildcards.items())
params = dict(sm.params.items())
run_logged(
    sm.log[0],
    evaluate_stage,
    sm.config,
    w["dataset"],
    w["reference"],
    w["query"],
    w.get("method", params.get("method", "cnn")),
    sm.input.matches,
    sm.input.ground_truth,
    sm.output[0],
    params.get("labels"),
)
