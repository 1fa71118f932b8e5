"""Rule index_traverse: vprscale.datasets.stages.index_traverse."""

from vprscale.datasets.stages import index_traverse
from vprscale.log import run_rule

run_rule(snakemake, index_traverse)  # noqa: F821
