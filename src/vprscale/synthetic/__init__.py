"""Offline synthetic data: a route benchmark and an AMOS-style webcam archive, both seeded."""

from vprscale.synthetic.fractals import generate_fractal_store
from vprscale.synthetic.routes import render_route_benchmark
from vprscale.synthetic.webcams import generate_webcam_archive

__all__ = ["generate_fractal_store", "render_route_benchmark", "generate_webcam_archive"]
