"""Rule generate_fractals: vprscale.synthetic.fractals.generate_fractals."""

from vprscale.log import run_rule
from vprscale.synthetic.fractals import generate_fractals

run_rule(snakemake, generate_fractals)  # noqa: F821
