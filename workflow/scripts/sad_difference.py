"""SAD difference matrix of a traverse pair (vprscale.baselines.stages.difference_stage)."""

from vprscale.baselines.stages import difference_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
run_logged(sm.log[0], difference_stage, sm.config, sm.input.query, sm.input.reference, sm.output[0])
