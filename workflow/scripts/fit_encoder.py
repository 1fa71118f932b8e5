"""Rule fit_<encoder>: vprscale.encoders.encode.fit_encoder."""

from vprscale.encoders.encode import fit_encoder
from vprscale.log import run_rule

run_rule(snakemake, fit_encoder)  # noqa: F821
