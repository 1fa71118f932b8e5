"""cnn matches of every row (layer x encoder) of one model on one pair
(vprscale.deep.extract.cnn_match_rows_stage)."""

from vprscale.deep.extract import cnn_match_rows_stage
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
run_logged(
    sm.log[0],
    cnn_match_rows_stage,
    sm.config,
    sm.wildcards.model,
    sm.params.rows,
    dict(sm.input.items()),
    list(sm.output),
)
