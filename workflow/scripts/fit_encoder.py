"""Fit an encoder on the reference traverse's activations (vprscale.encoders.encode.fit_stage)."""

from vprscale.encoders.encode import fit_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
spec = sm.params.spec
run_logged(
    sm.log[0],
    fit_stage,
    sm.params.encoder,
    spec["conf"],
    spec["labels"],
    sm.input.features,
    sm.output[0],
    spec["plugin"],
    spec["chunk_size"],
)
