"""Benchmark of vprscale.deep.train: training images/s of ``train_one_epoch`` against a bare loop.

    python bench/bench_train.py [--store DIR] [--batch 50] [--iters 10] [--threads N]
                                [--workers 0,2] [--device cpu|cuda] [--amp] [--channels-last]
                                [--repeats 3] [--quick]

Network: ``vprscale.deep.nets.build_network("amosnet", C)`` (AlexNet-style, ``--input-size``
input, 227 by default; ``--norm`` its front end, e.g. the offline configs' 127 and lcn) when
``vprscale.deep.nets`` is importable, else a small AlexNet-shaped net defined here. Rows of the
table:

* ``bare loop``: forward, cross-entropy, backward, SGD step over pre-made batches already on the
  device (the ceiling for this network, batch and device);
* ``train_one_epoch (tensors)``: ``vprscale.deep.train.train_one_epoch`` fed the same pre-made
batches
  (a list as its loader), with the optimiser and schedule ``train`` builds: its overhead over
  the bare loop (statistics, scheduler, transfers) is the ratio;
* ``data loader (W workers)``: ``StoreDataset`` + ``make_loader`` over a curated store (JPEG
  decode with cv2 + the Caffe transform: random 227 crop + mirror of the 256x256 store images),
  without training, for each worker count of ``--workers``;
* ``train_one_epoch (store, W workers)``: the real thing, loader and training together.

Images/s are global (batch x iterations / wall time) after ``--warmup`` iterations; every row
runs once per round, ``--repeats`` interleaved rounds, and the table shows the best of each, so
that a busy machine (the load average is printed) favours none. Threads:
``--threads`` (default: every core) is ``torch.set_num_threads`` of the training process and the
OpenMP/MKL default; each data-loader worker decodes with one cv2 thread and one torch thread.
On a small CPU machine the workers compete with the training threads for the same cores, so the
end-to-end number is below both the loader's and the bare loop's. With ``--store`` an existing
curated store is read instead of writing a synthetic one (16 classes x 20 images, 256x256);
C is the store's class count.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--store", help="an existing curated store (default: write a synthetic one)")
    p.add_argument("--batch", type=int, default=50, help="batch size (default 50, the paper's)")
    p.add_argument("--iters", type=int, default=10, help="timed iterations per row")
    p.add_argument("--warmup", type=int, default=2, help="untimed iterations before each row")
    p.add_argument("--threads", type=int, default=os.cpu_count(), help="torch threads")
    p.add_argument("--workers", default="0,2", help="comma-separated data-loader worker counts")
    p.add_argument("--device", default=None, help="cpu or cuda (default: cuda if available)")
    p.add_argument("--amp", action="store_true", help="mixed precision (CUDA; bfloat16)")
    p.add_argument("--channels-last", action="store_true")
    p.add_argument("--repeats", type=int, default=3, help="rounds of bare loop vs ours (best)")
    p.add_argument(
        "--quick", action="store_true", help="batch 8, 3 iterations, 1 warm-up, 2 rounds"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--input-size", type=int, default=227, help="crop side (the offline configs: 127)"
    )
    p.add_argument(
        "--norm", default="none", help="the models' input_norm front end (config/scale.yaml: lcn)"
    )
    args = p.parse_args(argv)
    if args.quick:
        args.batch, args.iters, args.warmup, args.repeats = 8, 3, 1, 2
    args.workers = [int(w) for w in args.workers.split(",") if w.strip()]
    return args


ARGS = parse_args()
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, str(ARGS.threads))

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch import nn  # noqa: E402

from vprscale.deep import train as T  # noqa: E402
from vprscale.deep.store import StoreItem, read_store, write_store  # noqa: E402
from vprscale.io import write_image  # noqa: E402

STORE_SIZE, INPUT_SIZE, N_CLASSES, PER_CLASS = 256, 227, 16, 20


class SmallAlexNet(nn.Module):
    """AlexNet-shaped stand-in (conv1-5 with AlexNet's kernels and strides, narrower, one fc)."""

    def __init__(self, num_classes: int = N_CLASSES):
        super().__init__()
        self.conf = {"name": "small_alexnet", "num_classes": num_classes}
        self.features = nn.Sequential(
            nn.Conv2d(3, 48, 11, stride=4),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(3, 2),
            nn.Conv2d(48, 128, 5, padding=2, groups=2),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(3, 2),
            nn.Conv2d(128, 192, 3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(192, 192, 3, padding=1, groups=2),
            nn.ReLU(inplace=True),
            nn.Conv2d(192, 128, 3, padding=1, groups=2),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(3, 2),
        )
        self.fc = nn.Sequential(nn.Flatten(), nn.Dropout(0.5), nn.Linear(128 * 6 * 6, num_classes))

    def forward(self, x):
        return self.fc(self.features(x))


def build_model(num_classes: int = N_CLASSES):
    try:
        from vprscale.deep.nets import build_network, train_transform, val_transform
    except ImportError:
        transforms = simple_transform(True), simple_transform(False)
        return SmallAlexNet(num_classes), *transforms, "small AlexNet"
    size = ARGS.input_size
    model = build_network("amosnet", num_classes, input_size=size, init="kaiming")
    return (
        model,
        train_transform("amosnet", size, norm=ARGS.norm),
        val_transform("amosnet", size, norm=ARGS.norm),
        f"amosnet at {size} px, input_norm {ARGS.norm}",
    )


class simple_transform:  # noqa: N801 (used like a function)
    """Random (or centre) 227 crop + mirror, scaled to about [-1, 1]: a picklable transform."""

    def __init__(self, train: bool):
        self.train = train

    def __call__(self, img: np.ndarray, rng: np.random.Generator) -> torch.Tensor:
        m = img.shape[0] - INPUT_SIZE
        y, x = rng.integers(0, m + 1, 2) if self.train else (m // 2, m // 2)
        crop = img[y : y + INPUT_SIZE, x : x + INPUT_SIZE]
        if self.train and rng.random() < 0.5:
            crop = crop[:, ::-1]
        return torch.from_numpy(np.ascontiguousarray(crop)).permute(2, 0, 1).float() / 127.5 - 1


def make_store(root: Path) -> Path:
    """A synthetic curated store: N_CLASSES cameras x PER_CLASS noisy 256x256 JPEGs."""
    rng = np.random.default_rng(0)
    items = []
    for c in range(N_CLASSES):
        base = rng.integers(0, 256, (8, 8, 3)).repeat(32, 0).repeat(32, 1)
        for i in range(PER_CLASS):
            img = np.clip(base + rng.integers(-30, 30, base.shape), 0, 255).astype(np.uint8)
            rel = f"images/cam{c:02d}/{i:04d}.jpg"
            write_image(root / rel, img)
            split = "val" if i < 2 else "train"
            items.append(StoreItem(rel, f"cam{c:02d}", c, split, "synthetic", ""))
    n_val = 2 * N_CLASSES
    meta = {"kind": "curated", "size": STORE_SIZE, "n_classes": N_CLASSES}
    meta |= {"n_train": len(items) - n_val, "n_val": n_val}
    write_store(root, items, meta)
    return root


def sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def bare_loop(model, batches, device, amp_dtype, channels_last):
    """Forward, loss, backward, step over pre-made on-device batches; images/s after warm-up."""
    opt = torch.optim.SGD(model.parameters(), lr=0.001, momentum=0.9, weight_decay=0.005)
    crit = nn.CrossEntropyLoss()
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    on_device = [(x.to(device, memory_format=fmt), y.to(device)) for x, y in batches]
    model.train()
    t0 = None
    for i, (x, y) in enumerate(on_device):
        if i == ARGS.warmup:
            sync(device)
            t0 = time.perf_counter()
        with torch.autocast(device.type, dtype=amp_dtype or torch.float32, enabled=bool(amp_dtype)):
            loss = crit(model(x), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    sync(device)
    return ARGS.iters * ARGS.batch / (time.perf_counter() - t0)


def epoch_rate(model, loader, device, conf, amp_dtype, n_iters):
    """images/s of train_one_epoch over ``loader`` (after a warm-up call)."""
    opt = T.build_optimizer(model, conf)
    sched = torch.optim.lr_scheduler.StepLR(opt, conf["lr_step"], conf["gamma"])
    crit = nn.CrossEntropyLoss()
    kwargs = dict(amp_dtype=amp_dtype, channels_last=conf["channels_last"])
    warm, timed = loader
    T.train_one_epoch(model, crit, opt, sched, warm, device, **kwargs)
    out = T.train_one_epoch(model, crit, opt, sched, timed, device, **kwargs)
    assert out["iteration"] == n_iters, out["iteration"]
    return out["images_per_s"]


class StoreStream:
    """One persistent loader over the store's training stream, handed out epoch by epoch: each
    ``pair()`` is ``warmup`` iterations then ``iters`` timed ones (workers start only once)."""

    def __init__(self, ds, workers, pin, seed):
        self.sampler = T.StreamBatchSampler(len(ds), ARGS.batch, seed, ARGS.iters, 10**9)
        self.loader = T.make_loader(ds, self.sampler, workers, pin, seed=seed)
        self.epoch = 0

    def _view(self, start):
        epoch, sampler, loader = self.epoch, self.sampler, self.loader
        self.epoch += 1

        class View:
            def __iter__(self):
                sampler.set_epoch(epoch, None if start is None else epoch * ARGS.iters + start)
                return iter(loader)

        return View()

    def pair(self):
        return self._view(ARGS.iters - min(ARGS.warmup, ARGS.iters)), self._view(None)


def loader_rate(stream):
    warm, timed = stream.pair()
    for _ in warm:
        pass
    t0 = time.perf_counter()
    n = sum(len(y) for _, y in timed)
    return n / (time.perf_counter() - t0)


def main():
    torch.set_num_threads(ARGS.threads)
    device = torch.device(ARGS.device or ("cuda" if torch.cuda.is_available() else "cpu"))
    amp_dtype = torch.bfloat16 if ARGS.amp and device.type == "cuda" else None
    if device.type == "cuda":
        torch.backends.cudnn.benchmark = True
    conf = T.merge_conf({"batch_size": ARGS.batch, "channels_last": ARGS.channels_last})
    with tempfile.TemporaryDirectory() as tmp:
        store_dir = Path(ARGS.store) if ARGS.store else make_store(Path(tmp))
        store = read_store(store_dir)
        return run(device, amp_dtype, conf, store_dir, store)


def run(device, amp_dtype, conf, store_dir, store):
    # the network has the store's class count: a --store of 256 cameras has 256 targets
    n_classes = store.n_classes
    torch.manual_seed(ARGS.seed)
    model, train_tf, _, name = build_model(n_classes)
    fmt = torch.channels_last if ARGS.channels_last else torch.contiguous_format
    model.to(device, memory_format=fmt)
    state = {k: v.clone() for k, v in model.state_dict().items()}
    gen = torch.Generator().manual_seed(ARGS.seed)
    batches = [
        (
            torch.randn(ARGS.batch, 3, ARGS.input_size, ARGS.input_size, generator=gen),
            torch.randint(0, n_classes, (ARGS.batch,), generator=gen),
        )
        for _ in range(ARGS.warmup + ARGS.iters)
    ]
    print(
        f"network {name}, batch {ARGS.batch}, {ARGS.iters} timed iterations after {ARGS.warmup}, "
        f"device {device}, torch threads {torch.get_num_threads()} of {os.cpu_count()} cores, "
        f"amp {amp_dtype}, channels_last {ARGS.channels_last}, torch {torch.__version__}, "
        f"load average {os.getloadavg()[0]:.1f}",
        flush=True,
    )
    tensors = (batches[: ARGS.warmup], batches[ARGS.warmup :])
    ds = T.StoreDataset(store, "train", train_tf, ARGS.seed)
    pin = device.type == "cuda"
    print(f"store {store_dir}: {len(ds)} train images {store.size}x{store.size}")
    streams = {w: StoreStream(ds, w, pin, ARGS.seed) for w in ARGS.workers}
    rates: dict[str, list[float]] = {}

    def measure(what, fn):
        model.load_state_dict(state)
        rates.setdefault(what, []).append(fn())
        return f"{what} {rates[what][-1]:.1f}"

    for r in range(ARGS.repeats):  # interleaved rounds, best of each: fair on a busy machine
        done = [
            measure(
                "bare loop (tensors)",
                lambda: bare_loop(model, batches, device, amp_dtype, ARGS.channels_last),
            ),
            measure(
                "train_one_epoch (tensors)",
                lambda: epoch_rate(model, tensors, device, conf, amp_dtype, ARGS.iters),
            ),
        ]
        for w, stream in streams.items():
            done.append(measure(f"data loader ({w} workers)", lambda s=stream: loader_rate(s)))
            done.append(
                measure(
                    f"train_one_epoch (store, {w} workers)",
                    lambda s=stream: epoch_rate(
                        model, s.pair(), device, conf, amp_dtype, ARGS.iters
                    ),
                )
            )
        print(f"round {r + 1} (images/s): " + ", ".join(done), flush=True)
    del streams

    best = {what: max(values) for what, values in rates.items()}
    bare = best["bare loop (tensors)"]
    print(f"load average {os.getloadavg()[0]:.1f}")
    print()
    print(
        f"| {'what (best of ' + str(ARGS.repeats) + ')':38s} | {'images/s':>9s} | {'x bare':>6s} |"
    )
    print(f"|{'-' * 40}|{'-' * 11}|{'-' * 8}|")
    for what, rate in best.items():
        print(f"| {what:38s} | {rate:9.1f} | {rate / bare:6.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
