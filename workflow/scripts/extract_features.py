"""Per-layer features of one traverse (vprscale.deep.extract.extract_stage)."""

from vprscale.deep.extract import extract_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
run_logged(
    sm.log[0],
    extract_stage,
    sm.config,
    sm.wildcards.model,
    sm.input.model,
    sm.input.index,
    sm.output[0],
    sm.threads,
)
