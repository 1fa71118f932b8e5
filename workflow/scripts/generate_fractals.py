"""Generate a fractal pre-training store (vprscale.synthetic.generate_fractal_store)."""

from pathlib import Path

from vprscale.log import run_logged
from vprscale.synthetic import generate_fractal_store

sm = snakemake  # noqa: F821
out_dir = Path(sm.output[0]).parent
run_logged(sm.log[0], generate_fractal_store, sm.params.conf, out_dir, num_workers=sm.threads)
