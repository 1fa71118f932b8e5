"""Place-classification training of AMOSNet / HybridNet-style networks on a curated store.

Chen et al. (ICRA 2017) train AlexNet-like networks as place classifiers (one class per webcam)
with softmax loss and SGD: lr 0.01 divided by 10 every 60k iterations, momentum 0.9, weight decay
0.005, batch 50, 120k iterations. This module is that recipe as one function::

    train(conf, model, store_dir, out_dir, train_transform, val_transform) -> summary

over a *curated store* (``manifest.csv`` + ``store.json``, images already resized at curation)
and any ``nn.Module`` that maps a ``(N, 3, H, W)`` float batch to ``(N, n_classes)`` logits. The
model and the transforms are arguments, so this module does not depend on ``vprscale.deep.nets``.

Layout of ``out_dir`` (only rank 0 writes, every file atomically)::

    config.yaml     resolved conf, seed, git revision, torch version, world size, store summary
    checkpoint.pt   everything a resumed run needs (below); every checkpoint_every iterations
    history.csv     one row per validation pass (HISTORY_COLUMNS)
    curves.png      loss and top-1 against iterations, train and val
    model.pt        final weights + model conf + class count + summary; written LAST, so its
                    presence means training finished

Decisions
---------
*Schedule.* Everything counts SGD iterations, as Caffe does: ``StepLR(lr_step, gamma)`` is stepped
once per iteration (lr = lr * gamma ** (i // lr_step) at iteration i, Caffe's ``step`` policy).
An "epoch" is ``val_every`` iterations (epoch e covers iterations ``[e * val_every, (e + 1) *
val_every)``, the last one may be shorter): after each, the validation split is evaluated and a
history row written. Biases get ``bias_lr_mult`` x the lr and ``bias_decay_mult`` x the weight
decay (2 and 0 by default, as in Caffe's reference CaffeNet ``train_val.prototxt``, the Caffe
recipe the paper's networks follow; set both to 1 for plain PyTorch SGD). PyTorch's SGD applies
the lr after the momentum (Caffe before it); the two agree except in the momentum carried across
an lr step.

*Seeds.* ``train`` seeds python, numpy and torch with ``seed + rank`` when it starts (dropout
masks; the data order and augmentations have their own seeded generators). The initial weights
are those of the model passed in: build it after ``seed_everything(seed)`` for a run that the
seed determines entirely.

*Data order.* Training samples are one endless stream: stream position ``p`` (iteration
``p // batch_size``, slot ``p % batch_size``) is item ``perm_k[p % n]`` of the ``k = p // n``-th
seeded permutation of the train split, so the order is a function of the seed and the iteration
only (not of epochs, workers, world size or interruptions). Augmentation randomness of a sample
is ``np.random.default_rng`` seeded from (seed, split, stream position, item index), given to the
transform as ``rng``: results do not depend on ``num_workers``.

*Resume granularity: any checkpointed iteration.* A checkpoint stores the iteration, the epoch,
the partial train statistics of the epoch and the RNG states; the sampler restarts at that
iteration inside its epoch, so a resumed run sees the same batches, augmentations and dropout
masks as an uninterrupted one and ends with the same weights (bit-identical on CPU with the same
thread count, whatever ``num_workers``; the test kills a run with SIGKILL to check it). Every
rank's RNG states are saved; resuming with another world size keeps the data order but not the
dropout masks (a warning says so). Resuming refuses a checkpoint whose conf differs in a key of
``RESULT_KEYS`` (they change the weights or the history rows), or whose store differs, naming the
keys; ``iterations`` may change (a finished run is extended from its last checkpoint, with the
same weights as a longer run from the start), as may ``checkpoint_every``, ``channels_last`` and
``deterministic`` (same maths, other float rounding at most).

*Multi-GPU (DDP).* Switched on by ``WORLD_SIZE`` > 1 in the environment (torchrun sets ``RANK``,
``WORLD_SIZE``, ``LOCAL_RANK``); NCCL on CUDA, gloo on CPU. ``batch_size`` is the **global**
batch (the paper's 50), split across ranks: rank r takes slots r, r + W, r + 2W, ... of each
global batch, so 50 on 4 GPUs is 13 + 13 + 12 + 12. Each rank's mean loss is scaled by
``n_r * W / batch_size`` before backward, so DDP's gradient average is exactly the gradient of
the global batch mean, whatever the split; a DDP run therefore equals a single-process run of the
same seed up to float summation order (dropout aside: each rank draws its own masks, from seed +
rank). Validation is sharded over ranks and summed with ``all_reduce``.

*AMP.* ``amp: true`` on CUDA autocasts the forward pass to ``amp_dtype``: ``bfloat16`` (default;
same exponent range as float32, no loss scaling needed, native on A100/H100) or ``float16``
(with a ``GradScaler``, whose state goes into the checkpoint). On CPU ``amp`` is ignored with a
warning.

Under torchrun (any script that calls ``train``; ``python -m torch.distributed.run`` is the same)::

    python train_script.py                                      # CPU or one GPU, no DDP
    torchrun --standalone --nproc_per_node 1 train_script.py    # one GPU through torchrun
    torchrun --standalone --nproc_per_node 8 train_script.py    # 8 GPUs of one machine
    torchrun --nnodes 2 --nproc_per_node 8 --rdzv-backend c10d --rdzv-endpoint HOST:29500 \
        train_script.py                                         # 2 machines (shared out_dir)

``num_workers`` loader processes run per rank. Every rank reads ``out_dir`` at the start (to
resume), so on several machines it must be a shared folder.
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
import random
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import DataLoader, Dataset, DistributedSampler, Sampler

from vprscale.defaults import as_float, as_int, merge_defaults
from vprscale.io import atomic_path, read_image, save_text
from vprscale.log import logger

DEFAULT_TRAIN_CONF: dict[str, Any] = {
    # Seed of the data order, the augmentations and the RNGs (dropout); python, numpy and torch
    # are seeded with seed + rank at the start. Build the model after seed_everything(seed) for
    # initial weights that the seed determines too.
    "seed": 0,
    # Total SGD iterations (the paper: 120k).
    "iterations": 120_000,
    # Global batch size over all ranks (the paper: 50); split across DDP ranks.
    "batch_size": 50,
    # Base learning rate (the paper: 0.01).
    "lr": 0.01,
    # Iterations between lr divisions by 1/gamma (the paper: every 60k).
    "lr_step": 60_000,
    # Factor applied to the lr every lr_step iterations (the paper: 0.1).
    "gamma": 0.1,
    # SGD momentum (the paper: 0.9).
    "momentum": 0.9,
    # L2 weight decay (the paper: 0.005).
    "weight_decay": 0.005,
    # Multiplier of the lr for biases (1-d parameters): Caffe CaffeNet's lr_mult 2.
    "bias_lr_mult": 2.0,
    # Multiplier of the weight decay for biases: Caffe CaffeNet's decay_mult 0.
    "bias_decay_mult": 0.0,
    # Iterations between validation passes and history rows; one "epoch" is this many iterations.
    "val_every": 2000,
    # Iterations between checkpoints (a checkpoint is also written at the end).
    "checkpoint_every": 2000,
    # Mixed precision (CUDA only; ignored with a warning on CPU).
    "amp": False,
    # Autocast dtype when amp is on: "bfloat16" (no loss scaling) or "float16" (GradScaler).
    "amp_dtype": "bfloat16",
    # Model and batches in channels-last memory format (faster convolutions on tensor cores).
    "channels_last": False,
    # CUDA only: cudnn.deterministic and no cudnn.benchmark (reproducible); false = autotuned.
    "deterministic": True,
}

# Keys a resumed run must share with its checkpoint (they change the weights or the history).
RESULT_KEYS = (
    "seed",
    "batch_size",
    "lr",
    "lr_step",
    "gamma",
    "momentum",
    "weight_decay",
    "bias_lr_mult",
    "bias_decay_mult",
    "val_every",
    "amp",
    "amp_dtype",
)

HISTORY_COLUMNS = (
    "iteration",
    "epoch",
    "lr",
    "train_loss",
    "train_top1",
    "val_loss",
    "val_top1",
    "images_per_s",
)

AMP_DTYPES = {"bfloat16": torch.bfloat16, "float16": torch.float16}
CHECKPOINT_FORMAT = "vprscale.deep.train.checkpoint/1"
MODEL_FORMAT = "vprscale.deep.train.model/1"

Transform = Callable[[np.ndarray, np.random.Generator], torch.Tensor]


def merge_conf(conf: Mapping[str, Any] | None = None) -> dict:
    """``DEFAULT_TRAIN_CONF`` with ``conf`` over it, validated (``ValueError`` naming the key)."""
    c = merge_defaults(DEFAULT_TRAIN_CONF, conf, "train")
    for key, minimum in (
        ("seed", 0),
        ("iterations", 1),
        ("batch_size", 1),
        ("lr_step", 1),
        ("val_every", 1),
        ("checkpoint_every", 1),
    ):
        c[key] = as_int(c[key], f"train.{key}", minimum)
    for key in ("lr", "gamma", "momentum", "weight_decay", "bias_lr_mult", "bias_decay_mult"):
        c[key] = as_float(c[key], f"train.{key}")
        if not math.isfinite(c[key]):
            raise ValueError(f"train.{key} must be finite, got {c[key]!r}")
    if c["lr"] <= 0:
        raise ValueError(f"train.lr must be positive, got {c['lr']!r}")
    if c["gamma"] <= 0:
        raise ValueError(f"train.gamma must be positive, got {c['gamma']!r}")
    if not 0 <= c["momentum"] < 1:
        raise ValueError(f"train.momentum must be in [0, 1), got {c['momentum']!r}")
    for key in ("weight_decay", "bias_lr_mult", "bias_decay_mult"):
        if c[key] < 0:
            raise ValueError(f"train.{key} must be at least 0, got {c[key]!r}")
    for key in ("amp", "channels_last", "deterministic"):
        if not isinstance(c[key], bool):
            raise ValueError(f"train.{key} must be true or false, got {c[key]!r}")
    if c["amp_dtype"] not in AMP_DTYPES:
        raise ValueError(
            f"train.amp_dtype must be one of {', '.join(AMP_DTYPES)}, got {c['amp_dtype']!r}"
        )
    return c


# --------------------------------------------------------------------------------------------
# The curated store


MANIFEST_COLUMNS = ("image", "camera", "class_index", "split", "source", "timestamp")
SPLITS = ("train", "val")


@dataclass(frozen=True)
class StoreItem:
    """One manifest row: ``image`` is relative to the store folder."""

    image: str
    camera: str
    class_index: int
    split: str
    source: str
    timestamp: str


@dataclass
class CuratedStore:
    """A curated store read by ``load_store``: its folder, ``store.json`` and manifest rows."""

    root: Path
    meta: dict
    items: list[StoreItem] = field(repr=False)

    @property
    def size(self) -> int:
        return int(self.meta["size"])

    @property
    def n_classes(self) -> int:
        return int(self.meta["n_classes"])

    def split(self, name: str) -> list[StoreItem]:
        return [item for item in self.items if item.split == name]

    def class_names(self) -> list[str]:
        """Per class index, the camera(s) its images come from (``+``-joined, sorted)."""
        cams: list[set[str]] = [set() for _ in range(self.n_classes)]
        for item in self.items:
            cams[item.class_index].add(item.camera)
        return ["+".join(sorted(c)) for c in cams]

    def summary(self) -> dict:
        """What identifies the store's content for a resume check (and for config.yaml)."""
        return {
            "path": str(self.root),
            "size": self.size,
            "n_classes": self.n_classes,
            "n_train": sum(item.split == "train" for item in self.items),
            "n_val": sum(item.split == "val" for item in self.items),
        }


def load_store(store_dir: str | os.PathLike) -> CuratedStore:
    """Read a curated store; refuse a folder without ``store.json`` (written last by curation).

    Every manifest row is checked (columns, ``class_index`` in ``0..n_classes-1``, ``split`` in
    ``train``/``val``, a relative image path inside the store that exists); an error names the
    file and its line. The counts must match ``store.json``.
    """
    root = Path(store_dir)
    meta_file = root / "store.json"
    if not meta_file.is_file():
        raise ValueError(
            f"{root}: incomplete or not a curated store (no store.json; curation writes it last)"
        )
    import json

    try:
        meta = json.loads(meta_file.read_text())
    except ValueError as err:
        raise ValueError(f"{meta_file}: not valid JSON ({err})") from None
    if not isinstance(meta, dict) or meta.get("kind") != "curated":
        raise ValueError(f"{meta_file}: incomplete or not a curated store (kind is not 'curated')")
    for key in ("size", "n_classes", "n_train", "n_val"):
        value = meta.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"{meta_file}: {key!r} must be a non-negative integer, got {value!r}")
    n_classes = meta["n_classes"]
    manifest = root / "manifest.csv"
    if not manifest.is_file():
        raise ValueError(f"{root}: incomplete or not a curated store (no manifest.csv)")
    items: list[StoreItem] = []
    with open(manifest, newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in MANIFEST_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{manifest} line 1: missing column(s) {', '.join(missing)}")
        for row in reader:
            where = f"{manifest} line {reader.line_num}"
            if None in row or any(row[c] is None for c in MANIFEST_COLUMNS):
                raise ValueError(f"{where}: expected {len(reader.fieldnames)} fields")
            image = row["image"].strip()
            if not image or Path(image).is_absolute() or ".." in Path(image).parts:
                raise ValueError(f"{where}: image {image!r} is not a path inside the store")
            try:
                class_index = int(row["class_index"])
            except ValueError:
                raise ValueError(
                    f"{where}: class_index {row['class_index']!r} is not an integer"
                ) from None
            if not 0 <= class_index < n_classes:
                raise ValueError(
                    f"{where}: class_index {class_index} outside 0..{n_classes - 1} "
                    f"(store.json n_classes {n_classes})"
                )
            if row["split"] not in SPLITS:
                raise ValueError(f"{where}: split {row['split']!r} is not train or val")
            if not (root / image).is_file():
                raise ValueError(f"{where}: image file {root / image} not found")
            items.append(
                StoreItem(
                    image,
                    row["camera"],
                    class_index,
                    row["split"],
                    row["source"],
                    row["timestamp"],
                )
            )
    store = CuratedStore(root, meta, items)
    summary = store.summary()
    for key in ("n_train", "n_val"):
        if summary[key] != meta[key]:
            raise ValueError(
                f"{manifest}: {summary[key]} {key[2:]} rows but store.json says {key} {meta[key]}"
            )
    return store


# --------------------------------------------------------------------------------------------
# Data: dataset, samplers, loaders


def sample_rng(seed: int, split: str, position: int, index: int) -> np.random.Generator:
    """The augmentation RNG of one sample: a function of (seed, split, stream position, item)."""
    return np.random.default_rng([seed, SPLITS.index(split), position, index])


class StoreDataset(Dataset):
    """The images of one split of a curated store, decoded (cv2) and transformed.

    ``dataset[i]`` or ``dataset[(i, position)]`` returns ``(transform(rgb_uint8, rng), class)``
    with ``rng = sample_rng(seed, split, position, i)`` (``position`` defaults to ``i``): the
    training sampler passes each sample's stream position, so the same sample at the same
    iteration gets the same augmentation in any worker.
    """

    def __init__(self, store: CuratedStore, split: str, transform: Transform, seed: int = 0):
        if split not in SPLITS:
            raise ValueError(f"split must be train or val, got {split!r}")
        self.store = store
        self.split = split
        self.items = store.split(split)
        self.transform = transform
        self.seed = int(seed)

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, key: int | tuple[int, int]) -> tuple[torch.Tensor, int]:
        index, position = key if isinstance(key, tuple) else (key, key)
        item = self.items[index]
        path = self.store.root / item.image
        image = read_image(path)
        size = self.store.size
        if image.shape[:2] != (size, size):
            raise ValueError(
                f"{path}: image is {image.shape[1]}x{image.shape[0]}, the store's size is "
                f"{size}x{size} (curation resizes every image)"
            )
        x = self.transform(image, sample_rng(self.seed, self.split, position, index))
        return x, item.class_index


class StreamBatchSampler(DistributedSampler):
    """Batch sampler of the training stream: per iteration, this rank's part of the global batch.

    A ``DistributedSampler`` (``num_replicas`` ranks, this ``rank``, ``set_epoch``) that yields
    batches: for epoch e it yields one list of ``(item index, stream position)`` per iteration of
    ``[e * iterations_per_epoch, min((e + 1) * iterations_per_epoch, total_iterations))``, from
    ``start_iteration`` on (set by ``set_epoch``, to resume inside an epoch). The global batch of
    iteration i is stream positions ``i * batch_size ... (i + 1) * batch_size - 1`` (see
    ``item_at``); rank r takes every ``num_replicas``-th slot starting at r. With one replica it
    is the whole batch, so every world size sees the same global batches.
    """

    def __init__(
        self,
        num_items: int,
        batch_size: int,
        seed: int,
        iterations_per_epoch: int,
        total_iterations: int,
        num_replicas: int = 1,
        rank: int = 0,
    ):
        if num_items < 1:
            raise ValueError("the train split of the store is empty")
        if batch_size < num_replicas:
            raise ValueError(
                f"train.batch_size {batch_size} is smaller than the world size {num_replicas}"
            )
        super().__init__(
            range(num_items), num_replicas=num_replicas, rank=rank, shuffle=True, seed=seed
        )
        self.num_items = num_items
        self.batch_size = batch_size
        self.iterations_per_epoch = iterations_per_epoch
        self.total_iterations = total_iterations
        self.start_iteration = 0
        self._perm: tuple[int, np.ndarray] | None = None

    def epoch_range(self, epoch: int) -> tuple[int, int]:
        """Iterations ``[first, end)`` of ``epoch``."""
        first = epoch * self.iterations_per_epoch
        return first, min(first + self.iterations_per_epoch, self.total_iterations)

    def set_epoch(self, epoch: int, start_iteration: int | None = None) -> None:
        super().set_epoch(epoch)
        first, end = self.epoch_range(epoch)
        start = first if start_iteration is None else start_iteration
        if not first <= start <= end:
            raise ValueError(f"iteration {start} is outside epoch {epoch} ([{first}, {end}))")
        self.start_iteration = start

    def permutation(self, k: int) -> np.ndarray:
        """The k-th pass over the train split: a seeded permutation of its items."""
        if self._perm is None or self._perm[0] != k:
            rng = np.random.default_rng([self.seed, 1_000_003, k])
            self._perm = (k, rng.permutation(self.num_items))
        return self._perm[1]

    def item_at(self, position: int) -> int:
        """The train item at a stream position."""
        k, offset = divmod(position, self.num_items)
        return int(self.permutation(k)[offset])

    def rank_batch(self, iteration: int) -> list[tuple[int, int]]:
        """This rank's ``(item, position)`` pairs of the global batch of ``iteration``."""
        first = iteration * self.batch_size
        positions = range(first + self.rank, first + self.batch_size, self.num_replicas)
        return [(self.item_at(p), p) for p in positions]

    def __iter__(self) -> Iterator[list[tuple[int, int]]]:
        _, end = self.epoch_range(self.epoch)
        for iteration in range(self.start_iteration, end):
            yield self.rank_batch(iteration)

    def __len__(self) -> int:
        return self.epoch_range(self.epoch)[1] - self.start_iteration


class ShardSampler(Sampler):
    """Every ``num_replicas``-th index from ``rank`` (no padding): validation shards whose union
    is the split exactly once."""

    def __init__(self, num_items: int, num_replicas: int = 1, rank: int = 0):
        self.indices = range(rank, num_items, num_replicas)

    def __iter__(self) -> Iterator[int]:
        return iter(self.indices)

    def __len__(self) -> int:
        return len(self.indices)


def _worker_init(_worker_id: int) -> None:
    """Nothing to set: OpenCV's thread count (0 = no pool) is inherited from the parent, which
    :func:`make_loader` sets before forking; calling into cv2's pool here can deadlock."""


def make_loader(
    dataset: StoreDataset,
    sampler: Sampler,
    num_workers: int = 0,
    pin_memory: bool = False,
    batch_size: int | None = None,
    seed: int = 0,
) -> DataLoader:
    """A ``DataLoader`` over ``dataset``: ``sampler`` is a batch sampler when ``batch_size`` is
    None. Workers are persistent; the loader has its own generator, so creating its iterators
    never consumes the global torch RNG (dropout masks stay the same after a resume)."""
    if num_workers > 0:
        # OpenCV's thread pool does not survive fork(): a worker forked after this process ran
        # cv2 in several threads (curation, extraction, earlier tests) hangs in its first call
        # into the pool (even cv2.setNumThreads). Each worker decodes single-threaded anyway:
        # turn the pool off here, before the workers are forked; they inherit the setting.
        import cv2

        cv2.setNumThreads(0)
    common = dict(
        num_workers=num_workers,
        pin_memory=pin_memory,
        persistent_workers=num_workers > 0,
        worker_init_fn=_worker_init if num_workers > 0 else None,
        generator=torch.Generator().manual_seed(seed),
    )
    if batch_size is None:
        return DataLoader(dataset, batch_sampler=sampler, **common)
    return DataLoader(dataset, batch_size=batch_size, sampler=sampler, **common)


# --------------------------------------------------------------------------------------------
# Distributed set-up, seeding, RNG states


@dataclass
class DistInfo:
    """Where this process runs: rank, world size, local rank and device."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    initialized_here: bool = False

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def setup_distributed(device: str | torch.device | None = None) -> DistInfo:
    """Join the process group torchrun describes (``RANK``/``WORLD_SIZE``/``LOCAL_RANK``).

    ``WORLD_SIZE`` > 1 initialises ``torch.distributed`` (NCCL on CUDA, gloo on CPU) unless it
    already is; each rank uses ``cuda:LOCAL_RANK`` when ``device`` is None or ``"cuda"`` and CUDA
    is available, else the CPU.
    """
    env_world = int(os.environ.get("WORLD_SIZE", "1"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    if device is None:
        device = "cuda" if torch.cuda.is_available() else "cpu"
    device = torch.device(device)
    if device.type == "cuda" and device.index is None:
        device = torch.device("cuda", local_rank)
    if device.type == "cuda":
        torch.cuda.set_device(device)
    initialized_here = False
    if dist.is_available() and dist.is_initialized():
        rank, world = dist.get_rank(), dist.get_world_size()
    elif env_world > 1:
        backend = "nccl" if device.type == "cuda" else "gloo"
        dist.init_process_group(backend=backend, init_method="env://")
        initialized_here = True
        rank, world = dist.get_rank(), dist.get_world_size()
    else:
        rank, world = 0, 1
    return DistInfo(rank, world, local_rank, device, initialized_here)


def seed_everything(seed: int) -> None:
    """Seed python's ``random``, numpy's global RNG and torch (CPU and every CUDA device)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 (the global RNG is the point)
    torch.manual_seed(seed)


def rng_state(device: torch.device) -> dict:
    """This process's RNG states (python, numpy, torch CPU, CUDA of ``device``), torch-loadable
    with ``weights_only=True``."""
    np_state = np.random.get_state()  # noqa: NPY002
    state = {
        "python": random.getstate(),
        "numpy": {
            "key": torch.from_numpy(np_state[1].astype(np.int64)),
            "pos": int(np_state[2]),
            "has_gauss": int(np_state[3]),
            "cached_gaussian": float(np_state[4]),
        },
        "torch": torch.get_rng_state(),
    }
    if device.type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state(device)
    return state


def set_rng_state(state: dict, device: torch.device) -> None:
    """Restore states saved by ``rng_state``."""
    random.setstate(state["python"])
    npst = state["numpy"]
    np.random.set_state(  # noqa: NPY002
        (
            "MT19937",
            npst["key"].numpy().astype(np.uint32),
            npst["pos"],
            npst["has_gauss"],
            npst["cached_gaussian"],
        )
    )
    torch.set_rng_state(state["torch"])
    if device.type == "cuda" and "cuda" in state:
        torch.cuda.set_rng_state(state["cuda"], device)


def _unwrap(model: nn.Module) -> nn.Module:
    return model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model


def _world() -> int:
    return dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1


# --------------------------------------------------------------------------------------------
# One epoch of training, one evaluation pass


class EpochStats:
    """Running sums of one epoch on this rank: loss x samples, correct top-1, samples.

    Device tensors (float64 / int64), so training does not synchronise with the GPU each step.
    """

    def __init__(self, device: torch.device, state: Mapping[str, float] | None = None):
        state = state or {}
        self.loss_sum = torch.tensor(float(state.get("loss_sum", 0.0)), dtype=torch.float64)
        self.correct = torch.tensor(int(state.get("correct", 0)), dtype=torch.int64)
        self.count = torch.tensor(int(state.get("count", 0)), dtype=torch.int64)
        self.loss_sum, self.correct, self.count = (
            t.to(device) for t in (self.loss_sum, self.correct, self.count)
        )

    def add(self, mean_loss: torch.Tensor, logits: torch.Tensor, targets: torch.Tensor) -> None:
        n = targets.shape[0]
        self.loss_sum += mean_loss.detach().double() * n
        self.correct += (logits.detach().argmax(1) == targets).sum()
        self.count += n

    def reduced(self) -> dict:
        """Sums over all ranks (``all_reduce`` under DDP) as python numbers."""
        sums = torch.stack([self.loss_sum, self.correct.double(), self.count.double()])
        if _world() > 1:
            dist.all_reduce(sums)
        loss_sum, correct, count = sums.tolist()
        return {"loss_sum": loss_sum, "correct": int(round(correct)), "count": int(round(count))}


def _autocast(device: torch.device, amp_dtype: torch.dtype | None):
    if amp_dtype is None:
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=amp_dtype)


def _to_device(images, targets, device, channels_last):
    fmt = torch.channels_last if channels_last and images.dim() == 4 else torch.contiguous_format
    images = images.to(device, non_blocking=True, memory_format=fmt)
    return images, targets.to(device, non_blocking=True)


def train_one_epoch(
    model: nn.Module,
    criterion: nn.Module,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    loader: DataLoader,
    device: torch.device,
    *,
    start_iteration: int = 0,
    global_batch: int | None = None,
    scaler: torch.amp.GradScaler | None = None,
    amp_dtype: torch.dtype | None = None,
    channels_last: bool = False,
    stats: EpochStats | None = None,
    on_step: Callable[[int, EpochStats], None] | None = None,
    progress=None,
    num_classes: int | None = None,
) -> dict:
    """One pass over ``loader`` (one SGD step per batch; ``scheduler.step()`` after each).

    ``criterion`` returns the batch mean (``nn.CrossEntropyLoss()``). Under DDP, with
    ``global_batch`` given, each rank's loss is scaled by ``n_rank * world / global_batch`` so the
    averaged gradient is that of the global batch mean even when ranks hold unequal shares.
    ``amp_dtype`` autocasts the forward pass (CUDA); ``scaler`` scales fp16 losses.
    ``on_step(iteration, stats)`` is called after each step with the number of iterations done;
    ``stats`` carries partial sums of an interrupted epoch in. ``num_classes`` checks the model's
    output width on the first batch. Returns ``{"loss", "top1"}`` over the whole epoch (all
    ranks, including carried-in sums), ``lr`` (the weights' lr of the last step), ``iteration``
    (iterations done at the end), and this call's global ``images``, ``seconds`` (wall clock of
    the loop including data loading, excluding ``on_step``) and ``images_per_s``.
    """
    model.train()
    stats = stats if stats is not None else EpochStats(device)
    world = _world()
    iteration = start_iteration
    images_seen = 0
    lr = optimizer.param_groups[0]["lr"]
    t0 = time.perf_counter()
    paused = 0.0  # seconds spent in on_step (checkpoints), left out of images_per_s
    for images, targets in loader:
        images, targets = _to_device(images, targets, device, channels_last)
        with _autocast(device, amp_dtype):
            logits = model(images)
            if num_classes is not None and logits.shape[-1] != num_classes:
                raise ValueError(
                    f"the model has {logits.shape[-1]} outputs but the store {num_classes} classes"
                )
            loss = criterion(logits, targets)
        n = targets.shape[0]
        scale = n * world / global_batch if global_batch else 1.0
        objective = loss * scale if scale != 1.0 else loss
        optimizer.zero_grad(set_to_none=True)
        if scaler is not None:
            scaler.scale(objective).backward()
            scaler.step(optimizer)
            scaler.update()
        else:
            objective.backward()
            optimizer.step()
        lr = optimizer.param_groups[0]["lr"]
        scheduler.step()
        stats.add(loss, logits, targets)
        iteration += 1
        images_seen += n
        if progress is not None:
            progress.update(1)
            if iteration % 50 == 0:
                progress.set_postfix(loss=f"{loss.item():.3f}", lr=f"{lr:.2g}")
        if on_step is not None:
            t_pause = time.perf_counter()
            on_step(iteration, stats)
            paused += time.perf_counter() - t_pause
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    seconds = time.perf_counter() - t0 - paused
    sums = stats.reduced()
    if global_batch:
        images_total = (iteration - start_iteration) * global_batch
    else:
        images_total = images_seen * world
    count = max(sums["count"], 1)
    return {
        "loss": sums["loss_sum"] / count if sums["count"] else math.nan,
        "top1": sums["correct"] / count if sums["count"] else math.nan,
        "lr": lr,
        "iteration": iteration,
        "images": images_total,
        "seconds": seconds,
        "images_per_s": images_total / seconds if seconds > 0 else math.nan,
    }


@torch.no_grad()
def evaluate(
    model: nn.Module,
    criterion: nn.Module,
    loader: DataLoader,
    device: torch.device,
    *,
    amp_dtype: torch.dtype | None = None,
    channels_last: bool = False,
) -> dict:
    """Mean loss and top-1 accuracy of ``model`` (eval mode) over ``loader``: ``{loss, top1}``
    (and ``count``). Under DDP every rank evaluates its shard and the sums are all-reduced; an
    empty loader gives NaNs."""
    module = _unwrap(model)
    was_training = module.training
    module.eval()
    sums = torch.zeros(3, dtype=torch.float64, device=device)
    for images, targets in loader:
        images, targets = _to_device(images, targets, device, channels_last)
        with _autocast(device, amp_dtype):
            logits = module(images)
            loss = criterion(logits.float(), targets)
        n = targets.shape[0]
        sums[0] += loss.double() * n
        sums[1] += (logits.argmax(1) == targets).sum()
        sums[2] += n
    if _world() > 1:
        dist.all_reduce(sums)
    module.train(was_training)
    loss_sum, correct, count = sums.tolist()
    if count == 0:
        return {"loss": math.nan, "top1": math.nan, "count": 0}
    return {"loss": loss_sum / count, "top1": correct / count, "count": int(count)}


# --------------------------------------------------------------------------------------------
# Optimiser, checkpoints and outputs


def build_optimizer(model: nn.Module, conf: Mapping[str, Any]) -> torch.optim.SGD:
    """SGD with Caffe's multipliers: weights (``ndim > 1``) get lr and weight decay; biases and
    other 1-d parameters ``bias_lr_mult`` x lr and ``bias_decay_mult`` x weight decay."""
    weights, biases = [], []
    for p in model.parameters():
        if p.requires_grad:
            (weights if p.ndim > 1 else biases).append(p)
    groups = [{"params": weights, "lr": conf["lr"], "weight_decay": conf["weight_decay"]}]
    if biases:
        groups.append(
            {
                "params": biases,
                "lr": conf["lr"] * conf["bias_lr_mult"],
                "weight_decay": conf["weight_decay"] * conf["bias_decay_mult"],
            }
        )
    return torch.optim.SGD(groups, lr=conf["lr"], momentum=conf["momentum"])


def resume_conflicts(saved: Mapping[str, Any], conf: Mapping[str, Any]) -> list[str]:
    """The ``RESULT_KEYS`` in which a checkpoint's conf differs from ``conf``."""
    return [k for k in RESULT_KEYS if saved.get(k, DEFAULT_TRAIN_CONF[k]) != conf[k]]


def git_revision() -> dict:
    """``{"revision", "dirty"}`` of the git checkout holding this package (None outside git)."""
    here = str(Path(__file__).resolve().parent)
    try:
        rev = subprocess.run(
            ["git", "-C", here, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10
        )
        if rev.returncode != 0:
            return {"revision": None, "dirty": None}
        status = subprocess.run(
            ["git", "--no-optional-locks", "-C", here, "status", "--porcelain", "-uno"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        dirty = bool(status.stdout.strip()) if status.returncode == 0 else None
        return {"revision": rev.stdout.strip(), "dirty": dirty}
    except (OSError, subprocess.SubprocessError):
        return {"revision": None, "dirty": None}


def write_history(path: Path, rows: list[dict]) -> None:
    """``history.csv``: HISTORY_COLUMNS, floats in full precision, empty where NaN."""
    lines = [",".join(HISTORY_COLUMNS)]
    for row in rows:
        cells = []
        for col in HISTORY_COLUMNS:
            value = row[col]
            if isinstance(value, float):
                cells.append("" if math.isnan(value) else repr(value))
            else:
                cells.append(str(value))
        lines.append(",".join(cells))
    save_text(path, "\n".join(lines) + "\n")


def read_history(path: str | os.PathLike) -> list[dict]:
    """Rows of a ``history.csv`` (ints for iteration and epoch, floats else, NaN where empty)."""
    with open(path, newline="") as fh:
        return [
            {
                k: (int(v) if k in ("iteration", "epoch") else (float(v) if v else math.nan))
                for k, v in row.items()
            }
            for row in csv.DictReader(fh)
        ]


def plot_curves(path: Path, rows: list[dict], title: str = "") -> None:
    """``curves.png``: loss and top-1 against iterations, train and val (matplotlib, Agg)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 3.8), layout="constrained")
    FigureCanvasAgg(fig)
    its = [r["iteration"] for r in rows]
    for ax, key, label in zip(fig.subplots(1, 2), ("loss", "top1"), ("loss", "top-1"), strict=True):
        for split, style in (("train", "-o"), ("val", "-s")):
            values = [r[f"{split}_{key}"] for r in rows]
            if any(not math.isnan(v) for v in values):
                ax.plot(its, values, style, markersize=3, label=split)
        ax.set_xlabel("iteration")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend()
        if key == "top1":
            ax.set_ylim(-0.02, 1.02)
    if title:
        fig.suptitle(title)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100)


def _save_torch(path: Path, obj: Any) -> None:
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def _yaml_text(obj: Any) -> str:
    import yaml

    return yaml.safe_dump(obj, sort_keys=False, default_flow_style=False)


class _Log:
    """The package logger on rank 0, silent elsewhere."""

    def __init__(self, on: bool):
        self.on = on

    def __getattr__(self, name):
        return getattr(logger, name) if self.on else (lambda *a, **k: None)


# --------------------------------------------------------------------------------------------
# The outer loop


def train(
    conf: Mapping[str, Any] | None,
    model: nn.Module,
    store_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    train_transform: Transform,
    val_transform: Transform,
    num_workers: int = 0,
    device: str | torch.device | None = None,
    resume: bool = True,
) -> dict:
    """Train ``model`` (a place classifier with one output per store class) on a curated store.

    ``conf`` is merged over ``DEFAULT_TRAIN_CONF`` and validated. ``train_transform`` and
    ``val_transform`` map ``(rgb uint8 (size, size, 3), np.random.Generator)`` to a CHW float
    tensor. ``num_workers`` data-loader processes per rank (a runtime setting, not conf);
    ``device`` None = ``cuda:LOCAL_RANK`` if available, else CPU. Under torchrun
    (``WORLD_SIZE`` > 1) this joins the process group and trains with DDP.

    With ``resume`` (default): a ``model.pt`` whose conf matches means training is done (its
    summary is returned and its weights loaded into ``model``); otherwise a ``checkpoint.pt`` is
    restored (everything: weights, optimizer, scheduler, scaler, iteration, sampler position,
    epoch sums, history, RNG states) and training continues to ``iterations``. Without it, earlier
    outputs in ``out_dir`` are removed first. Returns the training summary (also in model.pt).
    """
    conf = merge_conf(conf)
    num_workers = as_int(num_workers, "num_workers", 0)
    out = Path(out_dir)
    paths = {
        name: out / name
        for name in ("config.yaml", "checkpoint.pt", "history.csv", "curves.png", "model.pt")
    }
    store = load_store(store_dir)
    store_summary = store.summary()
    env = setup_distributed(device)
    try:
        return _train(
            conf,
            model,
            store,
            store_summary,
            out,
            paths,
            train_transform,
            val_transform,
            num_workers,
            env,
            resume,
        )
    finally:
        if env.initialized_here:
            dist.destroy_process_group()


def _store_conflicts(saved: Mapping[str, Any], current: Mapping[str, Any]) -> list[str]:
    keys = ("size", "n_classes", "n_train", "n_val")
    return [f"store.{k}" for k in keys if saved.get(k) != current[k]]


def _train(
    conf,
    model,
    store,
    store_summary,
    out,
    paths,
    train_transform,
    val_transform,
    num_workers,
    env: DistInfo,
    resume,
) -> dict:
    log = _Log(env.is_main)
    device, world, rank = env.device, env.world_size, env.rank
    iterations, val_every = conf["iterations"], conf["val_every"]

    # ---- what is there already (all ranks read the same files, before anyone writes)
    final = ckpt = None
    if resume and paths["model.pt"].is_file():
        final = torch.load(paths["model.pt"], map_location="cpu", weights_only=True)
        saved = final["summary"]["conf"]
        bad = resume_conflicts(saved, conf) + _store_conflicts(
            final["summary"]["store"], store_summary
        )
        if bad:
            raise ValueError(
                f"{paths['model.pt']} was trained with a different {', '.join(bad)}; train into "
                "another folder or with resume=False"
            )
        if final["summary"]["iterations"] == iterations:
            _unwrap(model).load_state_dict(final["state_dict"])
            log.info("%s exists: training finished, nothing to do", paths["model.pt"])
            return final["summary"]
        # another length: continue (or stop) from the last checkpoint
    if resume and paths["checkpoint.pt"].is_file():
        ckpt = torch.load(paths["checkpoint.pt"], map_location="cpu", weights_only=True)
        if ckpt.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{paths['checkpoint.pt']}: not a vprscale.deep.train checkpoint")
        bad = resume_conflicts(ckpt["conf"], conf) + _store_conflicts(ckpt["store"], store_summary)
        if bad:
            changes = ", ".join(
                f"{k}: {ckpt['conf'].get(k)!r} -> {conf[k]!r}" for k in bad if k in conf
            )
            raise ValueError(
                f"cannot resume {paths['checkpoint.pt']}: it was written with a different "
                f"{', '.join(bad)} ({changes}); train into another folder or with resume=False"
            )
        if ckpt["iteration"] > iterations:
            raise ValueError(
                f"cannot resume {paths['checkpoint.pt']}: it is at iteration "
                f"{ckpt['iteration']}, beyond train.iterations {iterations}"
            )
    if world > 1:
        dist.barrier()
    if env.is_main:
        stale = ["model.pt"] if resume else list(paths)
        for name in stale:
            paths[name].unlink(missing_ok=True)
    if world > 1:
        dist.barrier()

    # ---- start: seeds, logs, config.yaml
    seed_everything(conf["seed"] + rank)
    if device.type == "cuda":
        torch.backends.cudnn.deterministic = conf["deterministic"]
        torch.backends.cudnn.benchmark = not conf["deterministic"]
    amp_dtype = None
    if conf["amp"]:
        if device.type != "cuda":
            log.warning("train.amp is ignored on %s (mixed precision on CUDA only)", device)
        else:
            amp_dtype = AMP_DTYPES[conf["amp_dtype"]]
            if amp_dtype == torch.bfloat16 and not torch.cuda.is_bf16_supported():
                log.warning("this GPU has no bfloat16: amp uses float16 with a GradScaler")
                amp_dtype = torch.float16
    git = git_revision() if env.is_main else {"revision": None, "dirty": None}
    model_conf = getattr(_unwrap(model), "conf", None)
    n_params = sum(p.numel() for p in model.parameters())
    log.debug("command line: %s", " ".join(sys.argv))
    log.info("train conf %s", conf)
    log.info(
        "seed %d, torch %s, device %s, world size %d, %d parameters, git %s%s",
        conf["seed"],
        torch.__version__,
        device,
        world,
        n_params,
        git["revision"],
        " (dirty)" if git["dirty"] else "",
    )
    log.info(
        "store %s: %d classes, %d train / %d val images of %dx%d; global batch %d (%s per rank)",
        store.root,
        store.n_classes,
        store_summary["n_train"],
        store_summary["n_val"],
        store.size,
        store.size,
        conf["batch_size"],
        "/".join(str(len(range(r, conf["batch_size"], world))) for r in range(world)),
    )
    if env.is_main:
        save_text(
            paths["config.yaml"],
            _yaml_text(
                _plain(
                    {
                        "train": conf,
                        "seed": conf["seed"],
                        "git_revision": git["revision"],
                        "git_dirty": git["dirty"],
                        "torch": str(torch.__version__),
                        "device": str(device),
                        "world_size": world,
                        "amp_dtype": str(amp_dtype).removeprefix("torch.") if amp_dtype else None,
                        "store": store_summary,
                        "model_conf": _plain(model_conf),
                        "resumed_from": ckpt["iteration"] if ckpt else None,
                        "command": sys.argv,
                    }
                )
            ),
        )

    # ---- model, optimiser, schedule, data
    module = _unwrap(model)
    module.to(device)
    if conf["channels_last"]:
        module.to(memory_format=torch.channels_last)
    optimizer = build_optimizer(module, conf)
    scheduler = torch.optim.lr_scheduler.StepLR(optimizer, conf["lr_step"], conf["gamma"])
    scaler = torch.amp.GradScaler("cuda") if amp_dtype == torch.float16 else None
    criterion = nn.CrossEntropyLoss()

    iteration, epoch, history, carried = 0, 0, [], None
    if ckpt is not None:
        module.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        scheduler.load_state_dict(ckpt["scheduler"])
        if scaler is not None and ckpt.get("scaler"):
            scaler.load_state_dict(ckpt["scaler"])
        iteration, epoch, history = ckpt["iteration"], ckpt["epoch"], list(ckpt["history"])
        carried = ckpt["epoch_stats"] if rank == 0 else None  # global partial sums on rank 0
        first, end = (epoch * val_every, min((epoch + 1) * val_every, iterations))
        if not first <= iteration <= end:  # a finished run extended: a new (partial) epoch
            epoch, carried = iteration // val_every, None
        log.info("resuming %s at iteration %d (epoch %d)", paths["checkpoint.pt"], iteration, epoch)
        if env.is_main:  # the history as of the checkpoint (later rows will be redone)
            write_history(paths["history.csv"], history)
    ddp_model = model
    if world > 1:
        ddp_model = nn.parallel.DistributedDataParallel(
            module, device_ids=[device.index] if device.type == "cuda" else None
        )

    pin = device.type == "cuda"
    train_ds = StoreDataset(store, "train", train_transform, conf["seed"])
    val_ds = StoreDataset(store, "val", val_transform, conf["seed"])
    sampler = StreamBatchSampler(
        len(train_ds), conf["batch_size"], conf["seed"], val_every, iterations, world, rank
    )
    train_loader = make_loader(train_ds, sampler, num_workers, pin, seed=conf["seed"])
    val_loader = make_loader(
        val_ds,
        ShardSampler(len(val_ds), world, rank),
        num_workers,
        pin,
        batch_size=-(-conf["batch_size"] // world),
        seed=conf["seed"],
    )

    def checkpoint(iteration_done: int, epoch_now: int, stats: EpochStats | None) -> None:
        states = [rng_state(device)]
        if world > 1:
            states = [None] * world
            dist.all_gather_object(states, rng_state(device))
        epoch_stats = stats.reduced() if stats is not None else None
        if not env.is_main:
            return
        _save_torch(
            paths["checkpoint.pt"],
            {
                "format": CHECKPOINT_FORMAT,
                "model": module.state_dict(),
                "optimizer": optimizer.state_dict(),
                "scheduler": scheduler.state_dict(),
                "scaler": scaler.state_dict() if scaler is not None else None,
                "iteration": iteration_done,
                "epoch": epoch_now,
                "epoch_stats": epoch_stats,
                "history": history,
                "conf": conf,
                "store": store_summary,
                "world_size": world,
                "rng": states,
                "torch": str(torch.__version__),
            },
        )
        log.debug("checkpoint at iteration %d", iteration_done)

    def on_step(iteration_done: int, stats: EpochStats) -> None:
        epoch_end = sampler.epoch_range(epoch)[1]
        if iteration_done % conf["checkpoint_every"] == 0 and iteration_done != epoch_end:
            checkpoint(iteration_done, epoch, stats)

    # RNG states last, so nothing between here and the first step consumes them
    if ckpt is not None:
        states = ckpt["rng"]
        if len(states) == world:
            set_rng_state(states[rank], device)
        else:
            log.warning(
                "checkpoint of world size %d resumed with %d: data order is the same, dropout "
                "masks are not",
                len(states),
                world,
            )
            seed_everything(conf["seed"] + rank + 7919 * iteration)

    from tqdm.auto import tqdm

    progress = tqdm(
        total=iterations, initial=iteration, desc="train", unit="it", disable=not env.is_main
    )
    t_start = time.perf_counter()
    seconds, images = 0.0, 0
    try:
        while iteration < iterations:
            sampler.set_epoch(epoch, start_iteration=iteration)
            stats = EpochStats(device, carried)
            carried = None
            result = train_one_epoch(
                ddp_model,
                criterion,
                optimizer,
                scheduler,
                train_loader,
                device,
                start_iteration=iteration,
                global_batch=conf["batch_size"],
                scaler=scaler,
                amp_dtype=amp_dtype,
                channels_last=conf["channels_last"],
                stats=stats,
                on_step=on_step,
                progress=progress,
                num_classes=store.n_classes,
            )
            iteration = result["iteration"]
            seconds += result["seconds"]
            images += result["images"]
            val = evaluate(
                ddp_model,
                criterion,
                val_loader,
                device,
                amp_dtype=amp_dtype,
                channels_last=conf["channels_last"],
            )
            row = {
                "iteration": iteration,
                "epoch": epoch,
                "lr": result["lr"],
                "train_loss": result["loss"],
                "train_top1": result["top1"],
                "val_loss": val["loss"],
                "val_top1": val["top1"],
                "images_per_s": result["images_per_s"],
            }
            history.append(row)
            log.info(
                "iteration %d/%d (epoch %d): lr %.3g, train loss %.4f top-1 %.3f, val loss %.4f "
                "top-1 %.3f, %.0f images/s",
                iteration,
                iterations,
                epoch,
                row["lr"],
                row["train_loss"],
                row["train_top1"],
                row["val_loss"],
                row["val_top1"],
                row["images_per_s"],
            )
            epoch += 1
            if env.is_main:
                write_history(paths["history.csv"], history)
                plot_curves(paths["curves.png"], history, title=str(out.name))
            if iteration % conf["checkpoint_every"] == 0 or iteration == iterations:
                checkpoint(iteration, epoch, None)
    finally:
        progress.close()
        del train_loader, val_loader  # stop persistent workers

    last = history[-1] if history else {}
    summary = {
        "iterations": iterations,
        "epochs": len(history),
        "train_loss": last.get("train_loss", math.nan),
        "train_top1": last.get("train_top1", math.nan),
        "val_loss": last.get("val_loss", math.nan),
        "val_top1": last.get("val_top1", math.nan),
        "seconds": seconds,
        "images_per_s": images / seconds if seconds > 0 else math.nan,
        "wall_seconds": time.perf_counter() - t_start,
        "world_size": world,
        "device": str(device),
        "resumed_from": ckpt["iteration"] if ckpt else None,
        "conf": conf,
        "store": store_summary,
        "git_revision": git["revision"],
    }
    if env.is_main:
        write_history(paths["history.csv"], history)
        if history:
            plot_curves(paths["curves.png"], history, title=str(out.name))
        _save_torch(
            paths["model.pt"],
            {
                "format": MODEL_FORMAT,
                "state_dict": module.state_dict(),
                "model_conf": _plain(model_conf),
                "num_classes": store.n_classes,
                "classes": store.class_names(),
                "summary": summary,
            },
        )
        log.info(
            "trained %d iterations: val top-1 %.3f, %s",
            iterations,
            summary["val_top1"],
            paths["model.pt"],
        )
    if world > 1:
        dist.barrier()  # no rank returns before model.pt exists
    return summary


def _plain(obj: Any) -> Any:
    """``obj`` as plain YAML/torch-safe data (dicts, lists, str, numbers, None)."""
    if obj is None or type(obj) in (bool, int, float, str):
        return obj
    if isinstance(obj, str):  # str subclasses (torch.__version__)
        return str(obj)
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    return str(obj)
