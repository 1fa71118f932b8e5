"""Rule match_bow: vprscale.baselines.bow.tfidf.match_bow."""

from vprscale.baselines.bow.tfidf import match_bow
from vprscale.log import run_rule

run_rule(snakemake, match_bow)  # noqa: F821
