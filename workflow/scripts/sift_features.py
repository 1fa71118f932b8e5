"""SIFT features of one traverse (vprscale.baselines.bow.sift_traverse_stage)."""

from vprscale.baselines.bow import sift_traverse_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
run_logged(sm.log[0], sift_traverse_stage, sm.config, sm.input.index, sm.output[0], sm.threads)
