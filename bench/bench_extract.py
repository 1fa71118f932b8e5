"""Extraction speed: vprscale's per-layer extraction against the best plain-PyTorch forward.

Both run the same network at 227x227 on the same batch of 50 in the same process, interleaved
over several rounds (this machine is shared and noisy; the best round of each is reported):

- plain: ``model(x)`` in eval mode under ``torch.inference_mode()``, model and batch in
  channels-last (the fastest plain configuration measured here);
- vprscale: :func:`vprscale.deep.nets.extract_features` returning every feature layer (conv3 ...
fc8)
  from one pass, as the ``extract_features`` rule runs it (channels-last), including the copies
  of each layer into the default memory format;
- vprscale + preprocessing: the same plus Caffe preprocessing of 50 uint8 images (resize to 256,
  crop, BGR, mean) with :func:`vprscale.deep.nets.preprocess.preprocess_batch`.

    python bench/bench_extract.py [--network amosnet] [--rounds 5] [--threads 2] [--quick]

Target: vprscale >= 90% of plain.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from vprscale.deep.nets import build_network, extract_features, network_layers
from vprscale.deep.nets.preprocess import preprocess_batch


def best_rate(fn, batch: int, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return batch / min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--network", default="amosnet")
    ap.add_argument("--batch", type=int, default=50)
    ap.add_argument("--size", type=int, default=227)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    ap.add_argument("--quick", action="store_true", help="batch 10, 2 rounds")
    args = ap.parse_args()
    if args.quick:
        args.batch, args.rounds = 10, 2
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model = build_network(args.network, input_size=args.size).eval()
    model = model.to(memory_format=torch.channels_last)
    layers = network_layers(args.network)
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (192, 256, 3), dtype=np.uint8) for _ in range(args.batch)]
    x = preprocess_batch(images, args.network, input_size=args.size)
    x_cl = x.contiguous(memory_format=torch.channels_last)

    def plain():
        with torch.inference_mode():
            model(x_cl)

    def ours():
        extract_features(model, x_cl, layers)

    def ours_with_preprocessing():
        batch = preprocess_batch(images, args.network, input_size=args.size)
        extract_features(model, batch.contiguous(memory_format=torch.channels_last), layers)

    rates: dict[str, list[float]] = {"plain": [], "vprscale": [], "vprscale+preprocess": []}
    for _ in range(args.rounds):
        rates["plain"].append(best_rate(plain, args.batch, 2))
        rates["vprscale"].append(best_rate(ours, args.batch, 2))
        rates["vprscale+preprocess"].append(best_rate(ours_with_preprocessing, args.batch, 2))
    base = max(rates["plain"])
    print(
        f"{args.network} at {args.size}x{args.size}, batch {args.batch}, {args.threads} threads, "
        f"best of {args.rounds} rounds; layers {', '.join(layers)}"
    )
    print(f"{'what':<22} {'images/s':>9} {'x plain':>8}")
    for name, values in rates.items():
        print(f"{name:<22} {max(values):9.1f} {max(values) / base:8.2f}")


if __name__ == "__main__":
    main()
