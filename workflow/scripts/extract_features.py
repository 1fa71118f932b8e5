"""Rule extract_features: vprscale.deep.extract.extract_features."""

from vprscale.deep.extract import extract_features
from vprscale.log import run_rule

run_rule(snakemake, extract_features)  # noqa: F821
