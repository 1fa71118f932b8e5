"""Rule sad_difference: vprscale.baselines.sad.sad_difference."""

from vprscale.baselines.sad import sad_difference
from vprscale.log import run_rule

run_rule(snakemake, sad_difference)  # noqa: F821
