"""Rule match_seqslam: vprscale.baselines.openseqslam.match_seqslam."""

from vprscale.baselines.openseqslam import match_seqslam
from vprscale.log import run_rule

run_rule(snakemake, match_seqslam)  # noqa: F821
