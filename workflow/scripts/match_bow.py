"""bow matches of a pair (vprscale.baselines.bow.bow_match_stage)."""

from vprscale.baselines.bow import bow_match_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
run_logged(
    sm.log[0], bow_match_stage, sm.params.matching, sm.input.query, sm.input.reference, sm.output[0]
)
