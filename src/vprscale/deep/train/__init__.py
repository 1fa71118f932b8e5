"""Place-classification training of AMOSNet / HybridNet-style networks on a curated store.

Chen et al. (ICRA 2017) train AlexNet-like networks as place classifiers (one class per webcam)
with softmax loss and SGD: lr 0.01 divided by 10 every 60k iterations, momentum 0.9, weight decay
0.005, batch 50, 120k iterations. This package is that recipe as one function::

    train(conf, model, store, out_dir, train_transform, val_transform) -> summary

over a *curated store* (:mod:`vprscale.deep.store`, images already resized at curation) and any
``nn.Module`` that maps a ``(N, 3, H, W)`` float batch to ``(N, n_classes)`` logits. The model and
the transforms are arguments, so this package does not depend on ``vprscale.deep.nets``.
Laid out as torchvision's classification reference:

- :mod:`~vprscale.deep.train.conf`: ``DEFAULT_TRAIN_CONF``, ``merge_conf``, ``RESULT_KEYS``;
- :mod:`~vprscale.deep.train.data`: the dataset over a store split, samplers and loaders;
- :mod:`~vprscale.deep.train.engine`: ``train_one_epoch``, ``evaluate``, ``build_optimizer``;
- :mod:`~vprscale.deep.train.losses`: the objective, ``train.loss``: the paper's ``softmax``, or
  ``supcon`` (not the paper's, for models of their own name) over conv place descriptors, with
  batches of whole places (``data.PlaceBatchSampler``), no val loss or top-1 (NaN; the held-out
  places judge it);
- :mod:`~vprscale.deep.train.distributed`: process group, seeds, RNG states;
- :mod:`~vprscale.deep.train.checkpoint`: checkpoints, the model file, ``resolve_resume``;
- :mod:`~vprscale.deep.train.outputs`: ``history.csv``, ``curves.png``, ``config.yaml``;
- :func:`train` here: setup, resume, loop, save; and :func:`train_model`, the rule's entry point
  (the one function here that builds a network: :mod:`vprscale.deep.models`, imported when
  called).

Layout of ``out_dir`` (only rank 0 writes, every file atomically)::

    config.yaml     resolved conf, seed, git revision, torch version, world size, store summary
    checkpoint.pt   everything a resumed run needs (below); every checkpoint_every iterations,
                    removed once model.pt is written (unless ``keep_checkpoint``)
    best.pt         (``select: places``) the best validation pass's weights so far; removed
                    with the checkpoint, since model.pt then holds them
    history.csv     one row per validation pass (HISTORY_COLUMNS, then with held-out places
                    their R@1 and AUC per condition at ``place_layer``)
    places.csv      the held-out places at iteration 0 and every validation pass, every layer
                    (:mod:`~vprscale.deep.train.places`); the header only without them
    curves.png      loss and top-1 against iterations, train and val (and the held-out places)
    train_inputs.json   (the pipeline's runs only) what the run started from (see
                    :func:`~vprscale.deep.train.checkpoint.resolve_resume`)
    model.pt        the model file (:data:`~vprscale.deep.train.checkpoint.MODEL_FORMAT`): final
                    weights, and in its meta the class count and names, the network's conf and
                    the summary; written LAST, so its presence means training finished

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
keys; ``iterations`` may change (a run trained with ``keep_checkpoint`` is extended from its final
checkpoint, with the same weights as a longer run from the start; by default the final checkpoint
is removed, and a longer run trains afresh from its initial weights, to the same weights), as may
``checkpoint_every``, ``channels_last`` and ``deterministic`` (same maths, other float rounding at
most).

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

import math
import os
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch import nn

from vprscale.deep.store import CuratedStore, read_store
from vprscale.deep.train.checkpoint import (
    MODEL_FORMAT,
    MidEpochCheckpoints,
    TrainState,
    remove_scratch,
    resolve_resume,
    restore_rng,
    save_checkpoint,
    save_torch,
    save_trained,
)
from vprscale.deep.train.conf import (
    AMP_DTYPES,
    DEFAULT_TRAIN_CONF,
    RESULT_KEYS,
    merge_conf,
    resume_conflicts,
    world_batches,
)
from vprscale.deep.train.data import (
    PlaceBatchSampler,
    ShardSampler,
    StoreDataset,
    StreamBatchSampler,
    Transform,
    build_loaders,
    make_loader,
    sample_rng,
)
from vprscale.deep.train.distributed import (
    DistInfo,
    barrier,
    seed_everything,
    setup_distributed,
    unwrap,
)
from vprscale.deep.train.engine import EpochStats, build_optimizer, evaluate, train_one_epoch
from vprscale.deep.train.losses import LOSSES, PlaceDescriptor, SupConLoss, build_objective
from vprscale.deep.train.outputs import (
    HISTORY_COLUMNS,
    RankLog,
    git_revision,
    plain,
    plot_curves,
    read_history,
    write_history,
    write_places,
    yaml_text,
)
from vprscale.defaults import as_int
from vprscale.io import load_torch, save_text
from vprscale.log import logger

__all__ = [
    "camera_groups",
    "AMP_DTYPES",
    "DEFAULT_TRAIN_CONF",
    "HISTORY_COLUMNS",
    "MODEL_FORMAT",
    "RESULT_KEYS",
    "DistInfo",
    "EpochStats",
    "LOSSES",
    "PlaceBatchSampler",
    "PlaceDescriptor",
    "ShardSampler",
    "StoreDataset",
    "StreamBatchSampler",
    "SupConLoss",
    "build_objective",
    "build_optimizer",
    "evaluate",
    "logger",
    "make_loader",
    "merge_conf",
    "read_history",
    "resume_conflicts",
    "sample_rng",
    "seed_everything",
    "train",
    "train_model",
    "train_one_epoch",
]


def train(
    conf: Mapping[str, Any],
    model: nn.Module,
    store: CuratedStore | str | os.PathLike,
    out_dir: str | os.PathLike,
    train_transform: Transform,
    val_transform: Transform,
    num_workers: int = 0,
    device: str | torch.device | None = None,
    resume: bool = True,
    meta: Mapping[str, Any] | None = None,
    inputs: Mapping[str, Any] | None = None,
    places: Any = None,
    keep_checkpoint: bool = False,
    groups: Any = None,
) -> dict:
    """Train ``model`` (a place classifier with one output per store class) on a curated store.

    ``conf`` is a train conf merged by :func:`merge_conf`; ``store`` a store folder or the store
    read from it. ``train_transform`` and ``val_transform`` map ``(rgb uint8 (size, size, 3),
    np.random.Generator)`` to a CHW float tensor. ``num_workers`` data-loader processes per rank
    (a runtime setting, not conf); ``device`` None = ``cuda:LOCAL_RANK`` if available, else CPU.
    Under torchrun (``WORLD_SIZE`` > 1) this joins the process group and trains with DDP.
    ``meta`` (what the model is: ``network``, ``input_size``, ...) goes into the model file's
    meta; ``inputs`` (what the run starts from) makes a checkpoint of other inputs stale.
    ``places``: a :class:`~vprscale.deep.train.places.PlaceValidation` of held-out places,
    measured at iteration 0 (the initial weights) and at every validation pass (history.csv's
    place columns at ``place_layer``, every layer in places.csv). ``keep_checkpoint``: keep
    ``checkpoint.pt`` (and ``best.pt``) once ``model.pt`` is written; by default both are
    removed then (:func:`~vprscale.deep.train.checkpoint.remove_scratch`), and also when a
    finished run is called again (a run killed between writing model.pt and removing them).
    ``groups``: each class's street (:func:`camera_groups`), which ``train.supcon.batch_by:
    world`` draws a batch's places by.

    What is resumed is :func:`~vprscale.deep.train.checkpoint.resolve_resume`'s decision: with
    ``resume`` (default) a finished ``model.pt`` of this conf means training is done (its summary
    is returned and its weights loaded into ``model``), else a ``checkpoint.pt`` is restored
    (weights, optimizer, scheduler, scaler, iteration, sampler position, epoch sums, history, RNG
    states) and training continues to ``iterations``. Returns the training summary.
    """
    store = store if isinstance(store, CuratedStore) else read_store(store)
    num_workers = as_int(num_workers, "num_workers", 0)
    out = Path(out_dir)
    _check_select(conf, places)
    by_world = world_batches(conf)
    if by_world and groups is None:
        raise ValueError(
            "train.supcon.batch_by is 'world' but no groups were given (each class's street: "
            "camera_groups of the archive's manifest)"
        )
    env = setup_distributed(device)
    try:
        start = resolve_resume(out, conf, store.summary(), env, resume=resume, inputs=inputs)
        if start.finished is not None:
            state_dict, finished = start.finished
            unwrap(model).load_state_dict(state_dict)
            log = RankLog(env.is_main)
            log.info("%s exists: training finished, nothing to do", out / "model.pt")
            if env.is_main and not keep_checkpoint:
                remove_scratch(out, log)
            return finished["summary"]
        state = _setup(conf, model, store, out, env, start.checkpoint)
        state.place_val = places
        if places is not None and env.is_main and not state.places:
            _validate_places(state)  # the initial weights: the random-init control's numbers
        sampler, train_loader, val_loader = build_loaders(
            store,
            state.conf,
            train_transform,
            val_transform,
            num_workers,
            env.world_size,
            env.rank,
            pin_memory=env.device.type == "cuda",
            groups=groups if by_world else None,
        )
        if start.checkpoint is not None:  # the RNG states last: nothing consumes them before
            restore_rng(start.checkpoint, state)
        t_start = time.perf_counter()
        try:
            _loop(state, sampler, train_loader, val_loader)
        finally:
            del train_loader, val_loader  # stop persistent workers
        summary = _summary(state, time.perf_counter() - t_start)
        if env.is_main:
            _write_history(state)
            _load_selected(state)
            save_trained(state, summary, meta)
            if not keep_checkpoint:  # model.pt written, every other output before it
                remove_scratch(out, state.log)
            state.log.info(
                "trained %d iterations: val top-1 %.3f, %s holds the weights of iteration %d "
                "(train.select %s)",
                state.conf["iterations"],
                summary["val_top1"],
                out / "model.pt",
                summary["selected_iteration"],
                state.conf["select"],
            )
        barrier(env)  # no rank returns before model.pt exists
        return summary
    finally:
        if env.initialized_here:
            dist.destroy_process_group()


def camera_groups(manifest: str | os.PathLike | None, store: CuratedStore) -> np.ndarray:
    """Each class's street, for ``train.supcon.batch_by: world``: the index of its camera's
    world in the archive manifest's ``worlds`` (written by the synthetic webcam generator when
    ``generate.cameras_per_world`` > 1). ``ValueError`` naming the file when there is no
    manifest, no ``worlds`` or a camera without one."""
    import json

    if not manifest:
        raise ValueError(
            "train.supcon.batch_by: world needs the archive's manifest.json (a synthetic webcam "
            "archive with generate.holdout_cameras and generate.cameras_per_world > 1)"
        )
    try:
        worlds = json.loads(Path(manifest).read_text()).get("worlds")
    except (OSError, ValueError, AttributeError) as err:
        raise ValueError(f"{manifest}: not a readable archive manifest ({err})") from None
    if not isinstance(worlds, dict) or not worlds:
        raise ValueError(
            f"{manifest}: no 'worlds' (which cameras share a street), which "
            "train.supcon.batch_by: world draws batches by: generate the archive with "
            "generate.cameras_per_world > 1, or set train.supcon.batch_by: place"
        )
    missing = [c for c in store.cameras if c not in worlds]
    if missing:
        raise ValueError(
            f"{manifest}: 'worlds' has no street for camera(s) {', '.join(missing[:5])} of the "
            f"store {store.root}"
        )
    index = {w: i for i, w in enumerate(dict.fromkeys(worlds[c] for c in store.cameras))}
    return np.array([index[worlds[c]] for c in store.cameras], dtype=np.int64)


def train_model(conf: dict, inputs: dict, output: dict, threads: int = 1) -> dict:
    """Rule ``train_model``: train a model on its curated store (:func:`train`).

    ``conf``: ``model`` (:func:`vprscale.deep.models.model_conf` of the model) and ``train`` (the
    config's ``train:`` with the model's ``models.<m>.train:`` over it, merged by
    :func:`merge_conf`). ``inputs``: ``store`` (the store's ``store.json``), and ``init`` or
    ``caffemodel`` as for :func:`vprscale.deep.models.init_model`. ``output``: ``model``,
    ``history`` and ``curves`` (all in ``results/models/<m>/``, beside ``config.yaml`` and,
    while training, ``checkpoint.pt``). ``threads``: torch threads; ``threads - 1`` data-loader
    workers.

    ``model.pt`` is written last, then ``checkpoint.pt`` and ``best.pt`` are removed (neither is
    an output of the rule). A ``checkpoint.pt`` left by a killed run with the same settings is
    resumed; one written with other settings or inputs (the job reran because they changed) is
    moved aside to ``checkpoint.pt.stale`` and training starts afresh
    (:func:`~vprscale.deep.train.checkpoint.resolve_resume`).
    """
    from vprscale.datasets.index import files_fingerprint
    from vprscale.deep.extract import mean_for
    from vprscale.deep.models import initial_model, mean_meta, model_meta, model_spec
    from vprscale.deep.nets import network_mean
    from vprscale.deep.nets.preprocess import CaffeTransform, Photometric, resize_for

    torch.set_num_threads(max(1, threads))
    mconf = conf["model"]
    name = mconf["model"]
    spec = model_spec(name, mconf)
    store = read_store(Path(inputs["store"]).parent)
    n_classes = store.n_classes
    init_file, caffemodel = inputs.get("init"), inputs.get("caffemodel")
    model = initial_model(mconf, n_classes, init_file, caffemodel)
    # what the run starts from: a checkpoint of another store or initial weights is stale too
    started_from = {
        "files": files_fingerprint(
            [p for p in (inputs["store"], init_file, caffemodel, inputs.get("mean")) if p]
        ),
        "model": mconf,
    }
    logger.info(
        "training %s (%s, weights %s) on %s: %d classes",
        name,
        spec.network,
        mconf["weights"],
        store.root,
        n_classes,
    )
    tconf = conf["train"]
    photometric = Photometric(**tconf["photometric"])
    mean_info = mean_meta(inputs.get("mean"), name)
    resize = resize_for(spec.input_size)
    mean = mean_for(mean_info, resize)
    if mean is None:
        mean = network_mean(spec.network)

    def transforms(train: bool) -> CaffeTransform:
        return CaffeTransform(
            spec.input_size, mean, train, resize, spec.input_norm, photometric if train else None
        )

    groups = camera_groups(inputs.get("holdout"), store) if world_batches(tconf) else None
    places = None
    if inputs.get("holdout"):
        from vprscale.deep.nets import NETWORKS
        from vprscale.deep.train.places import PlaceValidation

        places = PlaceValidation(
            inputs["holdout"],
            transforms(False),
            NETWORKS[spec.network].feature_layers,
            size=store.size,
        )
        if tconf["place_layer"] not in places.layers:
            raise ValueError(
                f"train.place_layer {tconf['place_layer']!r}: {spec.network} has the layers "
                f"{', '.join(places.layers)}"
            )
    summary = train(
        tconf,
        model,
        store,
        Path(output["model"]).parent,
        transforms(True),
        transforms(False),
        num_workers=loader_workers(threads, torch.cuda.is_available()),
        meta={**model_meta(mconf, n_classes), **mean_info},
        inputs=started_from,
        places=places,
        groups=groups,
    )
    chance = 1.0 / n_classes
    if summary.get("val_top1") is not None and summary["val_top1"] <= 1.5 * chance:
        logger.warning(
            "model %s: validation top-1 %.3f is at chance (%.3f for %d classes): it has learnt "
            "nothing measurable; its rows are no better than its random-init control",
            name,
            summary["val_top1"],
            chance,
            n_classes,
        )
    return summary


def loader_workers(threads: int, cuda: bool) -> int:
    """Data-loader worker processes for a training job of ``threads`` cores. On a GPU every
    core but one loads. On the CPU a worker process competes with the training threads for the
    same cores: on 2 cores loading in the training process is the faster (bench/bench_train.py
    on the 256-camera weather store, lcn_colour, 127 px, Zen 5: 0.83 of a bare loop against
    0.78 with one worker), so a CPU job of at most 2 threads loads in-process. The batches are
    the same either way (each sample's RNG is ``sample_rng(seed, split, position, index)``)."""
    if cuda or threads > 2:
        return max(0, threads - 1)
    return 0


def _setup(conf, model, store, out, env: DistInfo, ckpt: dict | None) -> TrainState:
    """Seeds, cudnn and amp settings, ``config.yaml``, the optimiser and schedule on the device,
    the checkpoint's state restored (its RNG states aside), and the DDP wrapper."""
    log = RankLog(env.is_main)
    device, world = env.device, env.world_size
    seed_everything(conf["seed"] + env.rank)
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
    module = unwrap(model)
    model_conf = getattr(module, "conf", None)
    summary = store.summary()
    log.debug("command line: %s", " ".join(sys.argv))
    log.info("train conf %s", conf)
    log.info(
        "seed %d, torch %s, device %s, world size %d, %d parameters, git %s%s",
        conf["seed"],
        torch.__version__,
        device,
        world,
        sum(p.numel() for p in model.parameters()),
        git["revision"],
        " (dirty)" if git["dirty"] else "",
    )
    log.info(
        "store %s: %d classes, %d train / %d val images of %dx%d; global batch %d (%s per rank)",
        store.root,
        store.n_classes,
        summary["n_train"],
        summary["n_val"],
        store.size,
        store.size,
        conf["batch_size"],
        "/".join(str(len(range(r, conf["batch_size"], world))) for r in range(world)),
    )
    if env.is_main:
        record = {
            "train": conf,
            "seed": conf["seed"],
            "git_revision": git["revision"],
            "git_dirty": git["dirty"],
            "torch": str(torch.__version__),
            "device": str(device),
            "world_size": world,
            "amp_dtype": str(amp_dtype).removeprefix("torch.") if amp_dtype else None,
            "store": summary,
            "model_conf": plain(model_conf),
            "resumed_from": ckpt["iteration"] if ckpt else None,
            "command": sys.argv,
        }
        save_text(out / "config.yaml", yaml_text(plain(record)))

    module.to(device)
    if conf["channels_last"]:
        module.to(memory_format=torch.channels_last)
    optimizer = build_optimizer(module, conf)
    objective, criterion = build_objective(conf, module)
    if conf["loss"] != "softmax":
        log.info(
            "loss %s over %s descriptors: %d places x %d images per batch, temperature %g",
            conf["loss"],
            conf["supcon"]["layer"],
            conf["batch_size"] // conf["supcon"]["images_per_place"],
            conf["supcon"]["images_per_place"],
            conf["supcon"]["temperature"],
        )
    state = TrainState(
        conf=dict(conf),
        env=env,
        out=out,
        store=store,
        module=module,
        model=objective if objective is not module else model,
        optimizer=optimizer,
        scheduler=torch.optim.lr_scheduler.StepLR(optimizer, conf["lr_step"], conf["gamma"]),
        scaler=torch.amp.GradScaler("cuda") if amp_dtype == torch.float16 else None,
        criterion=criterion,
        amp_dtype=amp_dtype,
        log=log,
        git=git,
        model_conf=model_conf,
    )
    if ckpt is not None:
        state.restore(ckpt)
        log.info(
            "resuming %s at iteration %d (epoch %d)",
            out / "checkpoint.pt",
            state.iteration,
            state.epoch,
        )
        if env.is_main:  # the history as of the checkpoint (later rows will be redone)
            write_history(out / "history.csv", state.history)
    if world > 1:  # the objective's module: the network, or its descriptor (supcon)
        state.model = nn.parallel.DistributedDataParallel(
            objective, device_ids=[device.index] if device.type == "cuda" else None
        )
    return state


def _loop(state: TrainState, sampler: StreamBatchSampler, train_loader, val_loader) -> None:
    """Epochs of ``val_every`` iterations until ``iterations``: train, validate, a history row,
    the curves, and a checkpoint every ``checkpoint_every`` iterations and at the end."""
    from tqdm.auto import tqdm

    conf, env = state.conf, state.env
    iterations = conf["iterations"]
    on_step = MidEpochCheckpoints(state, sampler)
    classifies = conf["loss"] == "softmax"
    progress = tqdm(
        total=iterations, initial=state.iteration, desc="train", unit="it", disable=not env.is_main
    )
    try:
        while state.iteration < iterations:
            sampler.set_epoch(state.epoch, start_iteration=state.iteration)
            stats = EpochStats(env.device, state.carried)
            state.carried = None
            result = train_one_epoch(
                state.model,
                state.criterion,
                state.optimizer,
                state.scheduler,
                train_loader,
                env.device,
                start_iteration=state.iteration,
                global_batch=conf["batch_size"],
                scaler=state.scaler,
                amp_dtype=state.amp_dtype,
                channels_last=conf["channels_last"],
                stats=stats,
                on_step=on_step,
                progress=progress,
                num_classes=state.store.n_classes if classifies else None,
                top1=classifies,
            )
            state.iteration = result["iteration"]
            state.seconds += result["seconds"]
            state.images += result["images"]
            val = (
                evaluate(
                    state.model,
                    state.criterion,
                    val_loader,
                    env.device,
                    amp_dtype=state.amp_dtype,
                    channels_last=conf["channels_last"],
                )
                if classifies  # supcon: no class scores; the held-out places judge it
                else {"loss": math.nan, "top1": math.nan}
            )
            row = {
                "iteration": state.iteration,
                "epoch": state.epoch,
                "lr": result["lr"],
                "train_loss": result["loss"],
                "train_top1": result["top1"],
                "val_loss": val["loss"],
                "val_top1": val["top1"],
                "images_per_s": result["images_per_s"],
            }
            if state.place_val is not None and env.is_main:
                row.update(_validate_places(state))
                _consider_best(state, row)
            state.history.append(row)
            state.log.info(
                "iteration %d/%d (epoch %d): lr %.3g, train loss %.4f top-1 %.3f, val loss %.4f "
                "top-1 %.3f, %.0f images/s",
                state.iteration,
                iterations,
                state.epoch,
                row["lr"],
                row["train_loss"],
                row["train_top1"],
                row["val_loss"],
                row["val_top1"],
                row["images_per_s"],
            )
            state.epoch += 1
            if env.is_main:
                _write_history(state)
            if state.iteration % conf["checkpoint_every"] == 0 or state.iteration == iterations:
                save_checkpoint(state, state.iteration)
    finally:
        progress.close()


def _validate_places(state: TrainState) -> dict:
    """The held-out places at this iteration: their rows appended to ``state.places``; returns
    the history columns at ``place_layer`` (logged)."""
    from vprscale.deep.train.places import place_long_rows, place_row

    pv, layer = state.place_val, state.conf["place_layer"]
    t0 = time.perf_counter()
    result = pv(state.module, state.env.device)
    state.places = [r for r in state.places if r["iteration"] != state.iteration]
    state.places += place_long_rows(result, state.iteration)
    row = place_row(result, layer, pv.conditions)
    state.log.info(
        "iteration %d: held-out places (%d, %s) R@1 / AUC %s (%.1f s)",
        state.iteration,
        len(pv),
        layer,
        ", ".join(
            f"{c} {row[f'place_{c}_r1']:.3f}/{row[f'place_{c}_auc']:.3f}" for c in pv.conditions
        ),
        time.perf_counter() - t0,
    )
    return row


def _check_select(conf: Mapping[str, Any], places: Any) -> None:
    """``train.select: places`` needs held-out places with the ``select_conditions``."""
    if conf["select"] != "places":
        return
    if places is None:
        raise ValueError(
            "train.select is 'places' but the run has no held-out places (give the webcam "
            "archive holdout_cameras, or use train.select: last)"
        )
    unknown = [c for c in conf["select_conditions"] if c not in places.conditions]
    if unknown:
        raise ValueError(
            f"train.select_conditions: {', '.join(unknown)} not among the held-out conditions "
            f"({', '.join(places.conditions)})"
        )


def _select_score(state: TrainState, row: Mapping[str, Any]) -> float:
    conditions = state.conf["select_conditions"] or state.place_val.conditions
    return float(np.mean([row[f"place_{c}_auc"] for c in conditions]))


def _consider_best(state: TrainState, row: Mapping[str, Any]) -> None:
    """``train.select: places``: keep this pass's weights in ``best.pt`` when their held-out
    score beats the best so far (the earliest pass wins a tie)."""
    if state.conf["select"] != "places":
        return
    score = _select_score(state, row)
    if math.isnan(score):  # e.g. a condition without queries: never selected on
        state.log.warning(
            "iteration %d: no held-out score (NaN) at %s; this pass cannot be selected",
            state.iteration,
            state.conf["place_layer"],
        )
        return
    if state.best is not None and not score > state.best["score"]:
        return
    save_torch(
        state.out / "best.pt",
        {"iteration": state.iteration, "score": score, "state_dict": state.module.state_dict()},
    )
    state.best = {"iteration": state.iteration, "score": score}
    state.log.info(
        "iteration %d: held-out score %.4f (mean AUC at %s) is the best so far: best.pt",
        state.iteration,
        score,
        state.conf["place_layer"],
    )


def _load_selected(state: TrainState) -> None:
    """The weights model.pt keeps into ``state.module``: the best pass's (``best.pt``) with
    ``train.select: places``, else the final ones as they are."""
    if state.conf["select"] != "places":
        return
    if state.best is None:
        raise RuntimeError(
            f"{state.out}: train.select is 'places' but no validation pass gave a held-out score "
            "(none ran, or every score was NaN); use train.select: last"
        )
    best = load_torch(state.out / "best.pt", "best weights")
    if best["iteration"] != state.best["iteration"]:
        raise RuntimeError(
            f"{state.out / 'best.pt'} holds iteration {best['iteration']}, the checkpoint's "
            f"best is iteration {state.best['iteration']}: delete the folder and retrain"
        )
    state.module.load_state_dict(best["state_dict"])


def _write_history(state: TrainState) -> None:
    write_history(state.out / "history.csv", state.history)
    write_places(state.out / "places.csv", state.places)  # header only without held-out places
    if state.history:
        plot_curves(
            state.out / "curves.png",
            state.history,
            title=str(state.out.name),
            places=state.places,
            place_layer=state.conf["place_layer"],
            selected=state.best["iteration"] if state.best else None,
        )


def _summary(state: TrainState, wall_seconds: float) -> dict:
    last = state.history[-1] if state.history else {}
    seconds = state.seconds
    return {
        "iterations": state.conf["iterations"],
        "epochs": len(state.history),
        "train_loss": last.get("train_loss", math.nan),
        "train_top1": last.get("train_top1", math.nan),
        "val_loss": last.get("val_loss", math.nan),
        "val_top1": last.get("val_top1", math.nan),
        "seconds": seconds,
        "images_per_s": state.images / seconds if seconds > 0 else math.nan,
        "wall_seconds": wall_seconds,
        "world_size": state.env.world_size,
        "device": str(state.env.device),
        "resumed_from": state.resumed_from,
        "selected_iteration": (
            state.best["iteration"]
            if state.conf["select"] == "places" and state.best
            else state.iteration
        ),
        "selected_score": state.best["score"] if state.best else None,
        "conf": state.conf,
        "store": state.store.summary(),
        "git_revision": state.git["revision"],
    }
