"""Rule bow_vocabulary: vprscale.baselines.bow.vocabulary.bow_vocabulary."""

from vprscale.baselines.bow.vocabulary import bow_vocabulary
from vprscale.log import run_rule

run_rule(snakemake, bow_vocabulary)  # noqa: F821
