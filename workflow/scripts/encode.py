"""Rule encode_<encoder>: vprscale.encoders.encode.encode."""

from vprscale.encoders.encode import encode
from vprscale.log import run_rule

run_rule(snakemake, encode)  # noqa: F821
