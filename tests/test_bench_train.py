"""bench/bench_train.py on an existing store (``--store``): the network gets the store's class
count, so a store of more cameras than the bench's own 16 trains (its targets were out of range)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from vprscale.deep.store import StoreItem, write_store
from vprscale.io import write_image

BENCH = Path(__file__).resolve().parents[1] / "bench" / "bench_train.py"


def _store(root: Path, n_classes: int, per_class: int = 3, size: int = 96) -> Path:
    rng = np.random.default_rng(0)
    items = []
    for c in range(n_classes):
        for i in range(per_class):
            rel = f"images/cam{c:02d}/{i}.jpg"
            write_image(root / rel, rng.integers(0, 256, (size, size, 3), dtype=np.uint8))
            items.append(StoreItem(rel, f"cam{c:02d}", c, "val" if i == 0 else "train", "t", ""))
    n_val = n_classes
    meta = {"kind": "curated", "size": size, "n_classes": n_classes}
    write_store(root, items, meta | {"n_train": len(items) - n_val, "n_val": n_val})
    return root


def test_a_store_of_40_cameras_is_benchmarked_with_40_outputs(tmp_path):
    store = _store(tmp_path / "store", 40)
    args = ["--store", str(store), "--quick", "--input-size", "63", "--workers", "0"]
    args += ["--threads", "1", "--device", "cpu"]
    run = subprocess.run(
        [sys.executable, str(BENCH), *args], capture_output=True, text=True, timeout=300
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert "store " in run.stdout and "80 train images 96x96" in run.stdout
    rows = [line for line in run.stdout.splitlines() if line.startswith("| ")]
    names = [r.split("|")[1].strip() for r in rows]
    assert "bare loop (tensors)" in names and "train_one_epoch (store, 0 workers)" in names
    bare = next(r for r in rows if "bare loop" in r)
    assert float(bare.split("|")[3]) == 1.0  # the baseline's own ratio
