"""Rule verify_bow: vprscale.baselines.bow.verify.verify_bow."""

from vprscale.baselines.bow.verify import verify_bow
from vprscale.log import run_rule

run_rule(snakemake, verify_bow)  # noqa: F821
