"""cnn matches of every layer of one model on one pair (vprscale.extract.cnn_match_layers_stage)."""

from vprscale.extract import cnn_match_layers_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
w = sm.wildcards
run_logged(
    sm.log[0],
    cnn_match_layers_stage,
    sm.config,
    w.model,
    sm.params.layers,
    sm.input.query,
    sm.input.reference,
    list(sm.output),
)
