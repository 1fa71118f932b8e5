"""Single-image SAD matches (vprscale.baselines.stages.sad_stage)."""

from vprscale.baselines.stages import sad_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
run_logged(sm.log[0], sad_stage, sm.config, dict(sm.input.items()), sm.output[0])
