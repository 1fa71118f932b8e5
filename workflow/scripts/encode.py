"""Encode one traverse's cached activations (vprscale.encoders.encode.encode_stage)."""

from vprscale.encoders.encode import encode_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
spec = sm.params.spec
run_logged(
    sm.log[0],
    encode_stage,
    sm.params.encoder,
    spec["conf"],
    spec["labels"],
    sm.input.features,
    sm.output[0],
    sm.input.get("state"),
    spec["plugin"],
    spec["chunk_size"],
)
