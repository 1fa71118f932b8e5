"""Rule similarity_figure: vprscale.eval.similarity.similarity_figure."""

from vprscale.eval.similarity import similarity_figure
from vprscale.log import run_rule

run_rule(snakemake, similarity_figure)  # noqa: F821
