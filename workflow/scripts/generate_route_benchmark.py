"""Rule generate_route_benchmark: vprscale.synthetic.routes.generate_route_benchmark."""

from vprscale.log import run_rule
from vprscale.synthetic.routes import generate_route_benchmark

run_rule(snakemake, generate_route_benchmark)  # noqa: F821
