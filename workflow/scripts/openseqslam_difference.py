"""OpenSeqSLAM's difference matrix of a pair
(vprscale.baselines.stages.openseqslam_difference_stage)."""

from vprscale.baselines.stages import openseqslam_difference_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
run_logged(
    sm.log[0],
    openseqslam_difference_stage,
    sm.config,
    sm.input.query,
    sm.input.reference,
    sm.output[0],
)
