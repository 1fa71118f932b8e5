"""vprscale's improved SeqSLAM matches (vprscale.baselines.stages.seqslam_improved_stage)."""

from vprscale.baselines.stages import seqslam_improved_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
run_logged(sm.log[0], seqslam_improved_stage, sm.config, sm.input[0], sm.output[0], sm.threads)
