"""Rule generate_webcams: vprscale.synthetic.webcams.generate_webcams."""

from vprscale.log import run_rule
from vprscale.synthetic.webcams import generate_webcams

run_rule(snakemake, generate_webcams)  # noqa: F821
