"""Rule seqslam_preprocess: vprscale.baselines.sad.seqslam_preprocess."""

from vprscale.baselines.sad import seqslam_preprocess
from vprscale.log import run_rule

run_rule(snakemake, seqslam_preprocess)  # noqa: F821
