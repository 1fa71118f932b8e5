"""Download a published .caffemodel (vprscale.models.download_weights)."""

from vprscale.log import run_logged
from vprscale.models import download_weights

sm = snakemake  # noqa: F821
run_logged(sm.log[0], download_weights, sm.wildcards.weightfile, sm.output[0])
