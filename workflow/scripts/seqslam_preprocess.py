"""Preprocess one traverse for SeqSLAM/SAD (vprscale.baselines.stages.preprocess_stage)."""

from vprscale.baselines.stages import preprocess_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
run_logged(sm.log[0], preprocess_stage, sm.config, sm.input.index, sm.output[0], sm.threads)
