"""Rule sift_features: vprscale.baselines.bow.sift.sift_features."""

from vprscale.baselines.bow.sift import sift_features
from vprscale.log import run_rule

run_rule(snakemake, sift_features)  # noqa: F821
