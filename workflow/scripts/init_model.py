"""Initial weights of a model that is not trained (vprscale.deep.models.init_stage)."""

from vprscale.deep.models import init_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
inputs = dict(sm.input.items())
run_logged(
    sm.log[0],
    init_stage,
    sm.config,
    sm.wildcards.model,
    sm.output[0],
    inputs.get("init"),
    inputs.get("caffemodel"),
)
