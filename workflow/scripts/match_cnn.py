"""Rule match_cnn_<group>: vprscale.match.cnn.match_cnn."""

from vprscale.log import run_rule
from vprscale.match.cnn import match_cnn

run_rule(snakemake, match_cnn)  # noqa: F821
