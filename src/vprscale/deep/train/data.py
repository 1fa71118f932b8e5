"""The data of training: the dataset over a curated store's split, the samplers (the seeded
training stream, the validation shards) and their loaders. See :mod:`vprscale.deep.train` for
the data order and why it is a function of the seed and the iteration only."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler, Sampler

from vprscale.deep.store import SPLITS, CuratedStore
from vprscale.io import read_image

Transform = Callable[[np.ndarray, np.random.Generator], torch.Tensor]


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


class PlaceBatchSampler(StreamBatchSampler):
    """The training stream of ``train.loss: supcon``: every global batch holds
    ``batch_size / images_per_place`` distinct cameras (classes), ``images_per_place`` train
    images of each, drawn from ``(seed, iteration)`` alone, so any iteration's batch is known
    without replaying the stream (resuming, any world size). Images of a camera are drawn
    without replacement while it has enough, and cameras without replacement while there are
    enough (else with). Stream positions (each sample's augmentation draws) run
    ``iteration * batch_size ...`` as in the parent; under DDP rank r takes the places
    r, r + world, ... whole, so that every positive pair lies on one rank.

    ``groups`` (one int per class, ``train.supcon.batch_by: world``: the street each camera
    stands on): a batch's places are then the cameras of as few groups as fill it, groups in a
    random order and the cameras of each in a random order, so that a place's negatives include
    the other cameras of its street (a few metres away, as a route's neighbouring frames are)
    instead of almost only other streets'.
    """

    def __init__(
        self,
        labels: np.ndarray,
        batch_size: int,
        images_per_place: int,
        seed: int,
        iterations_per_epoch: int,
        total_iterations: int,
        num_replicas: int = 1,
        rank: int = 0,
        groups: np.ndarray | None = None,
    ):
        labels = np.asarray(labels, dtype=np.int64)
        super().__init__(
            len(labels),
            batch_size,
            seed,
            iterations_per_epoch,
            total_iterations,
            num_replicas,
            rank,
        )
        k = int(images_per_place)
        if k < 2 or batch_size % k:
            raise ValueError(
                f"batch_size {batch_size} must be a multiple of images_per_place {k} (at least 2)"
            )
        self.images_per_place = k
        self.places_per_batch = batch_size // k
        if self.places_per_batch < num_replicas:
            raise ValueError(
                f"{self.places_per_batch} places per batch cannot be split over "
                f"{num_replicas} ranks"
            )
        self.by_class = [np.flatnonzero(labels == c) for c in range(int(labels.max()) + 1)]
        self.classes = np.array([c for c, items in enumerate(self.by_class) if len(items) >= 1])
        if len(self.classes) < 2:
            raise ValueError("supcon needs at least 2 classes with train images")
        self.groups: list[np.ndarray] | None = None
        if groups is not None:
            groups = np.asarray(groups, dtype=np.int64)
            if len(groups) < len(self.by_class):
                raise ValueError(f"{len(groups)} groups for {len(self.by_class)} classes")
            of = groups[self.classes]
            self.groups = [self.classes[of == g] for g in np.unique(of)]

    def global_batch(self, iteration: int) -> list[tuple[int, int]]:
        """The whole batch of ``iteration``: ``(item, position)`` place by place."""
        rng = np.random.default_rng([self.seed, 2_000_003, iteration])
        p, k = self.places_per_batch, self.images_per_place
        if self.groups is None:
            places = rng.choice(self.classes, size=p, replace=p > len(self.classes))
        else:  # whole streets, in a random order, until the batch is full
            places = np.concatenate(
                [rng.permutation(self.groups[g]) for g in rng.permutation(len(self.groups))]
            )
            places = places[:p] if len(places) >= p else rng.choice(places, size=p)
        first = iteration * self.batch_size
        batch = []
        for j, c in enumerate(places):
            items = self.by_class[c]
            picks = rng.choice(items, size=k, replace=k > len(items))
            batch += [(int(i), first + j * k + m) for m, i in enumerate(picks)]
        return batch

    def rank_batch(self, iteration: int) -> list[tuple[int, int]]:
        k = self.images_per_place
        batch = self.global_batch(iteration)
        return [
            pair
            for j in range(self.rank, self.places_per_batch, self.num_replicas)
            for pair in batch[j * k : (j + 1) * k]
        ]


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


def build_loaders(
    store: CuratedStore,
    conf: dict,
    train_transform: Transform,
    val_transform: Transform,
    num_workers: int,
    world: int,
    rank: int,
    pin_memory: bool,
    groups: np.ndarray | None = None,
) -> tuple[StreamBatchSampler, DataLoader, DataLoader]:
    """This rank's training stream (its sampler and loader) and validation shard loader;
    ``groups``: each class's street, for ``train.supcon.batch_by: world``."""
    train_ds = StoreDataset(store, "train", train_transform, conf["seed"])
    val_ds = StoreDataset(store, "val", val_transform, conf["seed"])
    if conf.get("loss", "softmax") == "supcon":
        sampler = PlaceBatchSampler(
            np.array([item.class_index for item in train_ds.items]),
            conf["batch_size"],
            conf["supcon"]["images_per_place"],
            conf["seed"],
            conf["val_every"],
            conf["iterations"],
            world,
            rank,
            groups=groups,
        )
    else:
        sampler = StreamBatchSampler(
            len(train_ds),
            conf["batch_size"],
            conf["seed"],
            conf["val_every"],
            conf["iterations"],
            world,
            rank,
        )
    train_loader = make_loader(train_ds, sampler, num_workers, pin_memory, seed=conf["seed"])
    val_loader = make_loader(
        val_ds,
        ShardSampler(len(val_ds), world, rank),
        num_workers,
        pin_memory,
        batch_size=-(-conf["batch_size"] // world),
        seed=conf["seed"],
    )
    return sampler, train_loader, val_loader
