"""Rule match_sad: vprscale.baselines.sad.match_sad."""

from vprscale.baselines.sad import match_sad
from vprscale.log import run_rule

run_rule(snakemake, match_sad)  # noqa: F821
