"""Rule ground_truth: vprscale.datasets.stages.ground_truth."""

from vprscale.datasets.stages import ground_truth
from vprscale.log import run_rule

run_rule(snakemake, ground_truth)  # noqa: F821
