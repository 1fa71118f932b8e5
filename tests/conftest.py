"""Shared test fixtures: paths to the repository and to the real data in ../shared/data, and a
headless Chromium for the report tests."""

from pathlib import Path

import hdf5plugin  # noqa: F401  (the caches' Zstandard filter, for tests that read them with h5py)
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture
def detach_log_handlers():
    """Tests of run_logged and run_stage attach handlers to the package logger (a terminal, a
    log file, the in-process router); leave none behind for other tests."""
    from vprscale.log import logger

    yield
    for handler in list(logger.handlers):
        logger.removeHandler(handler)
        handler.close()


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data not found at {SHARED_DATA}")
    return SHARED_DATA


def write_images(folder: Path, n: int, size=(32, 24), suffix=".png", name="img{}") -> list[Path]:
    """Write ``n`` small random RGB images; return their paths in order."""
    from vprscale.io import write_image

    rng = np.random.default_rng(len(str(folder)) + n)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n):
        path = folder / (name.format(i) + suffix)
        write_image(path, rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8))
        paths.append(path)
    return paths


@pytest.fixture(scope="session")
def chromium() -> str:
    """Debian's headless Chromium, installed with apt-get when missing. Skipped with the reason
    when it cannot be installed (not root, no apt); in CI (``CI`` set) that is a failure."""
    import os

    from report_browser import ensure_chromium

    path, reason = ensure_chromium()
    if path is None:
        if os.environ.get("CI"):
            pytest.fail(f"the browser tests must run in CI: {reason}")
        pytest.skip(reason)
    return path
