"""Download a published .caffemodel (vprscale.deep.models.download_weights)."""

from vprscale.deep.models import download_weights
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
run_logged(sm.log[0], download_weights, sm.wildcards.weightfile, sm.output[0])
