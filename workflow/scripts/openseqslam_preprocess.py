"""OpenSeqSLAM's preprocessing of one traverse
(vprscale.baselines.stages.openseqslam_preprocess_stage)."""

from vprscale.baselines.stages import openseqslam_preprocess_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
run_logged(
    sm.log[0], openseqslam_preprocess_stage, sm.config, sm.input.index, sm.output[0], sm.threads
)
