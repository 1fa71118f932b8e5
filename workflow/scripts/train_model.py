"""Train a model on its curated store (vprscale.deep.models.train_stage)."""

from pathlib import Path

from vprscale.deep.models import train_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
inputs = dict(sm.input.items())
run_logged(
    sm.log[0],
    train_stage,
    sm.config,
    sm.wildcards.model,
    inputs["store"],
    Path(sm.output.model).parent,
    inputs.get("init"),
    inputs.get("caffemodel"),
    sm.threads,
)
