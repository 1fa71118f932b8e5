"""Rule bow_encode: vprscale.baselines.bow.tfidf.bow_encode."""

from vprscale.baselines.bow.tfidf import bow_encode
from vprscale.log import run_rule

run_rule(snakemake, bow_encode)  # noqa: F821
