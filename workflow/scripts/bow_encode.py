"""tf-idf BoW vectors of one traverse (vprscale.baselines.bow.bow_encode_stage); a query's idf is
read
from its reference's BoW file."""

from vprscale.baselines.bow import bow_encode_stage, merge_bow_conf
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
run_logged(
    sm.log[0],
    bow_encode_stage,
    merge_bow_conf(sm.config.get("bow")),
    sm.input.sift,
    sm.input.vocabulary,
    sm.output[0],
    sm.input.get("idf"),
)
