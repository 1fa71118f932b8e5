"""List the frames of one traverse (vprscale.datasets.stages.index_stage)."""

from vprscale.datasets.stages import index_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
w = sm.wildcards
run_logged(sm.log[0], index_stage, sm.config, w.dataset, w.traverse, sm.output[0])
