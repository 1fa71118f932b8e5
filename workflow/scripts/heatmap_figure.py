"""Rule heatmap_figure: vprscale.eval.heatmaps.heatmap_figure."""

from vprscale.eval.heatmaps import heatmap_figure
from vprscale.log import run_rule

run_rule(snakemake, heatmap_figure)  # noqa: F821
