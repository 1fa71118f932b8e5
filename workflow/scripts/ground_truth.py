"""Ground truth of one traverse pair (vprscale.datasets.stages.ground_truth_stage)."""

from vprscale.datasets.stages import ground_truth_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
w = sm.wildcards
run_logged(
    sm.log[0],
    ground_truth_stage,
    sm.config,
    w.dataset,
    w.reference,
    w.query,
    sm.input.reference,
    sm.input.query,
    sm.output[0],
)
