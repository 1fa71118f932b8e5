"""Rule subset_store: vprscale.deep.scaling.subset_store."""

from vprscale.deep.scaling import subset_store
from vprscale.log import run_rule

run_rule(snakemake, subset_store)  # noqa: F821
