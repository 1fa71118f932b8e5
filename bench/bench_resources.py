"""What the full reproduction (config/paper.yaml) needs: compute, memory and disk per network.

    python bench/bench_resources.py [--input-size 227] [--batch 50] [--measure]
                                    [--tflops 10,25,50]

For each network at ``--input-size``, from its layer list (``vprscale.resources.network_profile``,
the numbers the workflow's ``resources: mem_mb`` are computed from): parameters and model
file size, forward GFLOP per image (2 x multiply-adds), the training FLOP of the paper's schedule
(120,000 iterations of ``--batch``, forward + backward = 3 x forward), the hours that takes at each
sustained rate of ``--tflops`` (an assumption, not a measurement: no GPU here), and the raw
float32 feature bytes per image of the six extracted layers. Then the training and extraction
jobs' ``mem_mb`` for paper.yaml's models.

``--measure`` also runs, each in a fresh process on this CPU, one SGD step of AMOSNet at
``--input-size`` on a batch of ``--batch`` (what training holds) and one extraction forward of a
batch of 50 with every layer tapped, and prints the peak RSS beside the estimate: the check that
the estimate bounds the real thing.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

ITERATIONS = 120_000  # the paper's schedule
NETWORKS = ("amosnet", "hybridnet", "caffenet", "placenet")


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e6


def measure_one(kind: str, input_size: int, batch: int) -> dict:
    """One training step or one extraction batch of AMOSNet in this process; peak RSS."""
    import torch

    from vprscale.deep import nets

    torch.manual_seed(0)
    model = nets.build_network("amosnet", None, input_size)
    x = torch.randn(batch, 3, input_size, input_size) * 60
    t0 = time.perf_counter()
    if kind == "train":
        opt = torch.optim.SGD(model.parameters(), lr=0.01, momentum=0.9, weight_decay=0.005)
        y = torch.randint(0, 2543, (batch,))
        loss = torch.nn.functional.cross_entropy(model(x), y)
        loss.backward()
        opt.step()
        # a checkpoint's copy of weights and optimizer state, as train() writes one
        _ = {k: v.clone() for k, v in model.state_dict().items()}
        _ = [s["momentum_buffer"].clone() for s in opt.state.values()]
    else:
        model.eval()
        layers = nets.network_layers("amosnet")
        with torch.inference_mode():
            feats = nets.extract_features(model, x, layers)
        _ = [f.float().contiguous().numpy().copy() for f in feats.values()]
    return {"seconds": time.perf_counter() - t0, "peak_rss_mb": peak_rss_mb()}


def measured(kind: str, input_size: int, batch: int) -> dict:
    cmd = [sys.executable, __file__, "--one", kind, "--input-size", str(input_size)]
    out = subprocess.run([*cmd, "--batch", str(batch)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--input-size", type=int, default=227)
    ap.add_argument("--batch", type=int, default=50)
    ap.add_argument("--tflops", default="10,25,50", help="assumed sustained TFLOP/s")
    ap.add_argument("--measure", action="store_true")
    ap.add_argument("--one", choices=("train", "extract"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(measure_one(args.one, args.input_size, args.batch)))
        return

    from vprscale.resources import FLOAT, MB, JobResources, network_profile

    s, b = args.input_size, args.batch
    rates = [float(r) for r in args.tflops.split(",")]
    head = f"{'network':10} {'params':>11} {'model MB':>9} {'GFLOP/img':>9} {'train PFLOP':>11}"
    head += "".join(f" {'h @' + format(r, 'g') + 'TF':>9}" for r in rates) + f" {'feat MB/img':>11}"
    print(f"input {s} x {s}, {ITERATIONS:,} iterations of {b} (forward + backward = 3 x forward)")
    print(head)
    for net in NETWORKS:
        p = network_profile(net, s)
        train = 3 * p.flops * b * ITERATIONS
        hours = "".join(f" {train / (r * 1e12) / 3600:9.2f}" for r in rates)
        feat = sum(p.features.values()) * FLOAT / MB
        print(
            f"{net:10} {p.params:11,} {p.param_mb:9.0f} {p.flops / 1e9:9.3f} "
            f"{train / 1e15:11.1f}{hours} {feat:11.3f}"
        )

    class _Plan:  # the two models of paper.yaml whose jobs are the heaviest
        from vprscale.deep.models import model_spec

        models = {
            "amosnet": model_spec("amosnet", {"network": "amosnet", "input_size": s}),
            "caffenet": model_spec("caffenet", {"network": "caffenet", "input_size": s}),
        }
        train_confs = {"amosnet": {"batch_size": b}}
        config = {"cnn": {"batch_size": 50}}
        subsets: dict = {}

        def holdout_file(self, name):
            return None

    est = JobResources(_Plan())
    train_mb, extract_mb = est.train_model("amosnet", threads=2), est.extract_features("amosnet")
    print(f"\nmem_mb estimates (AMOSNet): train_model {train_mb}, extract_features {extract_mb}")
    if args.measure:
        for kind, estimate in (("train", train_mb), ("extract", extract_mb)):
            got = measured(kind, s, b if kind == "train" else 50)
            print(
                f"measured {kind:8}: peak RSS {got['peak_rss_mb']:7.0f} MB "
                f"(estimate {estimate} MB, {got['seconds']:.1f} s)"
            )


if __name__ == "__main__":
    main()
