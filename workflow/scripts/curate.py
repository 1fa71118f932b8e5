"""Curate one webcam archive (vprscale.deep.curate.curate)."""

from pathlib import Path

from vprscale.deep.curate import curate
from vprscale.log import run_logged

sm = snakemake  # noqa: F821
out_dir = Path(sm.output[0]).parent
run_logged(sm.log[0], curate, sm.params.conf, sm.params.root, out_dir, num_workers=sm.threads)
