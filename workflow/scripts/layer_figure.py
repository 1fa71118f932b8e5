"""Rule layer_figure: vprscale.eval.layers.layer_figure."""

from vprscale.eval.layers import layer_figure
from vprscale.log import run_rule

run_rule(snakemake, layer_figure)  # noqa: F821
