"""Rule network_figure: vprscale.eval.internals.network_figure."""

from vprscale.eval.internals import network_figure
from vprscale.log import run_rule

run_rule(snakemake, network_figure)  # noqa: F821
