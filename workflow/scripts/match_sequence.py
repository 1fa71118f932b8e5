"""Sequence-match a cnn row's similarity matrix (vprscale.match.sequence.sequence_stage)."""

from vprscale.log import run_logged
from vprscale.match.sequence import sequence_stage

sm = snakemake  # noqa: F821
run_logged(sm.log[0], sequence_stage, sm.config, sm.input[0], sm.output[0], sm.threads)
