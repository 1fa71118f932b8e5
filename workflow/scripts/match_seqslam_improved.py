"""Rule match_seqslam_improved: vprscale.baselines.seqslam.match_seqslam_improved."""

from vprscale.baselines.seqslam import match_seqslam_improved
from vprscale.log import run_rule

run_rule(snakemake, match_seqslam_improved)  # noqa: F821
