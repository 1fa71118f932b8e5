"""Rule openseqslam_difference: vprscale.baselines.openseqslam.openseqslam_difference."""

from vprscale.baselines.openseqslam import openseqslam_difference
from vprscale.log import run_rule

run_rule(snakemake, openseqslam_difference)  # noqa: F821
