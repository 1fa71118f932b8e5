"""bow_verified matches: geometric verification of bow candidates
(vprscale.baselines.bow.verify_stage)."""

from vprscale.baselines.bow import merge_bow_conf, verify_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
run_logged(
    sm.log[0],
    verify_stage,
    merge_bow_conf(sm.config.get("bow")),
    sm.input.matches,
    sm.input.query,
    sm.input.reference,
    sm.output[0],
    sm.threads,
)
