"""The visual vocabulary of a reference traverse
(vprscale.baselines.bow.vocabulary_traverse_stage)."""

from vprscale.baselines.bow import vocabulary_traverse_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
run_logged(sm.log[0], vocabulary_traverse_stage, sm.config, sm.input[0], sm.output[0])
