"""Rule match_sequence: vprscale.match.sequence.match_sequence."""

from vprscale.log import run_rule
from vprscale.match.sequence import match_sequence

run_rule(snakemake, match_sequence)  # noqa: F821
