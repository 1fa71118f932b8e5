"""Rule openseqslam_preprocess: vprscale.baselines.openseqslam.openseqslam_preprocess."""

from vprscale.baselines.openseqslam import openseqslam_preprocess
from vprscale.log import run_rule

run_rule(snakemake, openseqslam_preprocess)  # noqa: F821
