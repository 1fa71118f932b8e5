"""Checkpoints (crash recovery), the model file, and the one decision of what a run resumes.

A checkpoint lives only while its run does: once ``model.pt`` is written it is removed, and so is
``best.pt`` (:func:`remove_scratch`, :data:`SCRATCH_FILES`).

``checkpoint.pt`` (:data:`CHECKPOINT_FORMAT`) holds everything a resumed run needs: weights,
optimiser, scheduler and scaler states, the iteration and epoch, the partial sums of the epoch,
the history, the conf and store it was written with, and every rank's RNG states.

A model file (``model.pt``, :data:`MODEL_FORMAT`) is one dict, like torchvision's checkpoints::

    {"format": "vprscale.model/1", "state_dict": <the weights>, "meta": {...}}

or, for a random-init control, ``"state_dict": {}`` and ``"seeded": {"conf": <model conf>,
"sha256": <digest of the weights>}``: the weights are rebuilt from the seed and checked.

written by :func:`save_model` alone, for the initial weights of a model
(:func:`vprscale.deep.models.init_model`) and at the end of training (:func:`save_trained`):
``meta`` says what the weights are (``model``, ``network``, ``num_classes``, ``input_size``,
``input_scale``, ``weights``, ...; a trained model adds ``classes``, ``model_conf`` and the
training ``summary``). :func:`read_model_file` reads it back and refuses anything else.

:func:`resolve_resume` makes every stale-or-resume decision of a run, before it writes anything.
"""

from __future__ import annotations

import hashlib
import json
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from torch import nn

from vprscale.deep.train.conf import resume_conflicts
from vprscale.deep.train.distributed import (
    DistInfo,
    barrier,
    rng_state,
    seed_everything,
    set_rng_state,
)
from vprscale.deep.train.outputs import RankLog, plain
from vprscale.io import DamagedFileError, atomic_path, load_torch, save_json

CHECKPOINT_FORMAT = "vprscale.deep.train.checkpoint/1"
MODEL_FORMAT = "vprscale.model/1"
# what a run writes into its folder (model.pt last: its presence means training finished)
OUTPUT_FILES = (
    "config.yaml",
    "checkpoint.pt",
    "history.csv",
    "places.csv",
    "curves.png",
    "best.pt",
    "model.pt",
)
# what only a run in progress needs: the checkpoint (crash recovery) and best.pt (train.select
# places: the best pass's weights, which model.pt holds once written). Removed once model.pt is
# written (remove_scratch); neither is a workflow output, so their removal reruns nothing.
SCRATCH_FILES = ("checkpoint.pt", "best.pt")
INPUTS_FILE = "train_inputs.json"


# the code a checkpoint depends on: a checkpoint of other training code is not resumed
_PACKAGE = Path(__file__).resolve().parents[2]  # src/vprscale
TRAINING_CODE = ("deep/train", "deep/nets", "deep/store.py", "deep/models.py")


def training_code() -> str:
    """sha256 of the training code (:data:`TRAINING_CODE` under the package: the loop, the
    networks, the store reader, the model files), recorded in every checkpoint."""
    digest = hashlib.sha256()
    for part in TRAINING_CODE:
        path = _PACKAGE / part
        for file in sorted(path.rglob("*.py")) if path.is_dir() else [path]:
            digest.update(str(file.relative_to(_PACKAGE)).encode() + b"\0" + file.read_bytes())
    return digest.hexdigest()


def save_torch(path: str | Path, obj: Any) -> None:
    """``torch.save`` atomically."""
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


# --------------------------------------------------------------------------------------------
# The model file


def save_model(
    path: str | Path,
    model: nn.Module,
    meta: Mapping[str, Any],
    seeded: Mapping[str, Any] | None = None,
) -> None:
    """Write the model file of ``model`` (its state dict) and ``meta``, atomically.

    ``seeded``: the model conf (:func:`vprscale.deep.models.model_conf`) of a model whose
    weights are its seeded random initialisation alone (a random-init control): the file then
    holds that conf and the weights' sha256 instead of the weights, and
    :func:`read_model_file` rebuilds them from the seed and checks the digest. A control of a
    paper-sized fc8 is ~90 MB of random numbers that no compressor shrinks; this is 2 kB.
    """
    data: dict[str, Any] = {"format": MODEL_FORMAT, "meta": dict(meta)}
    if seeded is None:
        data["state_dict"] = model.state_dict()
    else:
        data["state_dict"] = {}
        data["seeded"] = {"conf": dict(seeded), "sha256": state_dict_digest(model.state_dict())}
    save_torch(path, data)


def state_dict_digest(state_dict: Mapping[str, torch.Tensor]) -> str:
    """sha256 of a state dict: every tensor's name, dtype, shape and bytes, in order."""
    digest = hashlib.sha256()
    for key, value in state_dict.items():
        t = value.detach().cpu().contiguous()
        digest.update(f"{key}\0{t.dtype}\0{tuple(t.shape)}\0".encode())
        digest.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return digest.hexdigest()


_REBUILD_LOCK = threading.Lock()


def _rebuild_seeded(path: Path, seeded: Mapping[str, Any]) -> dict:
    """The weights of a seeded model file, rebuilt from its conf's seed; ``ValueError`` naming
    the file when they are not the ones it was written with (another torch, other code)."""
    from vprscale.deep.models import initial_model

    # initial_model seeds torch's global generator: one rebuild at a time in a process, and
    # the generator's state given back after it (in-process jobs share the process)
    with _REBUILD_LOCK, torch.random.fork_rng(devices=[]):
        state_dict = initial_model(dict(seeded["conf"])).state_dict()
    if state_dict_digest(state_dict) != seeded.get("sha256"):
        raise ValueError(
            f"{path}: a seeded model file (a random-init control), but the weights rebuilt from "
            f"its seed {seeded['conf'].get('seed')!r} differ from the ones it was written with "
            "(sha256 mismatch: another torch version or initialisation code); delete the file "
            "and rerun the rule that writes it"
        )
    return state_dict


def read_model_file(path: str | Path) -> tuple[dict, dict]:
    """``(state_dict, meta)`` of a model file (a seeded one's weights rebuilt and checked, see
    :func:`save_model`); an error names the file and what was expected."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"model file not found: {path}")
    data = load_torch(path, "model file")
    seeded = data.get("seeded") if isinstance(data, dict) else None
    if (
        not isinstance(data, dict)
        or data.get("format") != MODEL_FORMAT
        or not isinstance(data.get("state_dict"), dict)
        or not isinstance(data.get("meta"), dict)
        or (seeded is not None and not isinstance(seeded, dict))
    ):
        found = f"format {data.get('format')!r}" if isinstance(data, dict) else type(data).__name__
        raise ValueError(
            f"{path}: not a vprscale model file: expected a dict with format {MODEL_FORMAT!r}, "
            f"'state_dict' and 'meta', found {found} (rerun the rule that writes it)"
        )
    if seeded is not None:
        return _rebuild_seeded(path, seeded), data["meta"]
    return data["state_dict"], data["meta"]


# --------------------------------------------------------------------------------------------
# The state of a run and its checkpoint


@dataclass
class TrainState:
    """A training run: what its checkpoint holds (weights, optimiser, scheduler, scaler,
    ``iteration``, ``epoch``, ``history``, the epoch's partial sums ``carried`` in) and what the
    loop needs besides (the DDP-wrapped ``model``, ``criterion``, ``amp_dtype``, the store)."""

    conf: dict
    env: DistInfo
    out: Path
    store: Any  # vprscale.deep.store.CuratedStore
    module: nn.Module
    model: nn.Module  # module, or its DistributedDataParallel wrapper
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LRScheduler
    scaler: torch.amp.GradScaler | None
    criterion: nn.Module
    amp_dtype: torch.dtype | None
    log: RankLog
    git: dict = field(default_factory=dict)
    model_conf: Any = None
    iteration: int = 0
    epoch: int = 0
    history: list[dict] = field(default_factory=list)
    places: list[dict] = field(default_factory=list)  # places.csv rows (held-out places)
    place_val: Any = None  # vprscale.deep.train.places.PlaceValidation, or None
    best: dict | None = None  # train.select "places": iteration and score of best.pt's weights
    carried: dict | None = None  # global partial sums of the epoch resumed inside (rank 0)
    resumed_from: int | None = None
    seconds: float = 0.0  # training time, checkpoints left out
    images: int = 0

    def restore(self, ckpt: Mapping[str, Any]) -> None:
        """Weights, optimiser, scheduler, scaler, position and history of a checkpoint."""
        self.module.load_state_dict(ckpt["model"])
        self.optimizer.load_state_dict(ckpt["optimizer"])
        self.scheduler.load_state_dict(ckpt["scheduler"])
        if self.scaler is not None and ckpt.get("scaler"):
            self.scaler.load_state_dict(ckpt["scaler"])
        self.iteration, self.epoch = ckpt["iteration"], ckpt["epoch"]
        self.history = list(ckpt["history"])
        self.places = list(ckpt.get("places") or [])
        self.best = ckpt.get("best")
        self.carried = ckpt["epoch_stats"] if self.env.rank == 0 else None
        val_every, iterations = self.conf["val_every"], self.conf["iterations"]
        first, end = (self.epoch * val_every, min((self.epoch + 1) * val_every, iterations))
        if not first <= self.iteration <= end:  # a finished run extended: a new (partial) epoch
            self.epoch, self.carried = self.iteration // val_every, None
        self.resumed_from = ckpt["iteration"]


def restore_rng(ckpt: Mapping[str, Any], state: TrainState) -> None:
    """This rank's RNG states of ``ckpt`` (call it last, so nothing consumes them before the
    first step); a checkpoint of another world size keeps the data order, not the dropout."""
    states, env = ckpt["rng"], state.env
    if len(states) == env.world_size:
        set_rng_state(states[env.rank], env.device)
    else:
        state.log.warning(
            "checkpoint of world size %d resumed with %d: data order is the same, dropout "
            "masks are not",
            len(states),
            env.world_size,
        )
        seed_everything(state.conf["seed"] + env.rank + 7919 * state.iteration)


def save_checkpoint(state: TrainState, iteration: int, stats=None) -> None:
    """``checkpoint.pt`` at ``iteration`` of ``state.epoch``; ``stats`` (an ``EpochStats``) are
    the partial sums of an epoch checkpointed inside. Collective under DDP (every rank's RNG
    states and sums are gathered); rank 0 writes."""
    env = state.env
    states = [rng_state(env.device)]
    if env.world_size > 1:
        states = [None] * env.world_size
        dist.all_gather_object(states, rng_state(env.device))
    epoch_stats = stats.reduced() if stats is not None else None
    if not env.is_main:
        return
    save_torch(
        state.out / "checkpoint.pt",
        {
            "format": CHECKPOINT_FORMAT,
            "model": state.module.state_dict(),
            "optimizer": state.optimizer.state_dict(),
            "scheduler": state.scheduler.state_dict(),
            "scaler": state.scaler.state_dict() if state.scaler is not None else None,
            "iteration": iteration,
            "epoch": state.epoch,
            "epoch_stats": epoch_stats,
            "history": state.history,
            "places": state.places,
            "best": state.best,
            "conf": state.conf,
            "store": state.store.summary(),
            "world_size": env.world_size,
            "rng": states,
            "torch": str(torch.__version__),
            "code": training_code(),
        },
    )
    state.log.debug("checkpoint at iteration %d", iteration)


@dataclass
class MidEpochCheckpoints:
    """``on_step`` of :func:`~vprscale.deep.train.engine.train_one_epoch`: a checkpoint every
    ``checkpoint_every`` iterations inside an epoch (an epoch's end is checkpointed after its
    validation, by the loop)."""

    state: TrainState
    sampler: Any  # vprscale.deep.train.data.StreamBatchSampler

    def __call__(self, iteration: int, stats) -> None:
        epoch_end = self.sampler.epoch_range(self.state.epoch)[1]
        if iteration % self.state.conf["checkpoint_every"] == 0 and iteration != epoch_end:
            save_checkpoint(self.state, iteration, stats)


def save_trained(state: TrainState, summary: dict, meta: Mapping[str, Any] | None) -> None:
    """The model file at the end of training: the weights, ``meta`` (what the caller says the
    model is) with the class count and names, the network's conf and the summary."""
    store = state.store
    save_model(
        state.out / "model.pt",
        state.module,
        {
            **(meta or {}),
            "num_classes": store.n_classes,
            "classes": list(store.cameras),
            "model_conf": plain(state.model_conf),
            "summary": summary,
        },
    )


def remove_scratch(out: Path, log: RankLog) -> None:
    """Remove :data:`SCRATCH_FILES` of a finished run in ``out`` (call it on rank 0 once
    ``model.pt`` is written): ~3x a model's weights that nothing reads after training, since
    the final checkpoint is not resumed (:func:`_not_resumable`) and best.pt's weights are
    model.pt's. A run extended to more iterations then trains afresh from its initial weights
    (the same weights as an extension, at the cost of the earlier iterations)."""
    model = out / "model.pt"
    if not model.is_file():  # never before training finished: a killed run resumes from it
        raise RuntimeError(f"{model} is not written: the checkpoint is still needed")
    removed = []
    for name in SCRATCH_FILES:
        path = out / name
        if path.is_file():
            size = path.stat().st_size
            path.unlink()
            removed.append(f"{name} ({size / 2**20:.0f} MiB)")
    if removed:
        log.info("training finished: removed %s from %s", ", ".join(removed), out)


# --------------------------------------------------------------------------------------------
# What a run starts from


@dataclass
class Resume:
    """What :func:`resolve_resume` decided: a finished model file (nothing to do), a checkpoint
    to continue from, or neither (a fresh start)."""

    finished: tuple[dict, dict] | None = None  # (state_dict, meta) of model.pt
    checkpoint: dict | None = None


def store_conflicts(saved: Mapping[str, Any], current: Mapping[str, Any]) -> list[str]:
    keys = ("size", "n_classes", "n_train", "n_val")
    return [f"store.{k}" for k in keys if saved.get(k) != current[k]]


def _move_stale(out: Path, conf: Mapping[str, Any], inputs: Mapping, log: RankLog) -> dict | None:
    """The pipeline's rule: a checkpoint of other settings or other inputs is stale. Returns the
    checkpoint it read and left in place (None if none), so that it is not read twice."""
    checkpoint, inputs_file = out / "checkpoint.pt", out / INPUTS_FILE
    same_inputs = inputs_file.is_file() and json.loads(inputs_file.read_text()) == inputs
    saved = read_checkpoint(checkpoint, log) if checkpoint.is_file() else None
    if saved is not None:
        bad = resume_conflicts(saved.get("conf", {}), conf) + ([] if same_inputs else ["inputs"])
        if bad:
            stale = checkpoint.with_name("checkpoint.pt.stale")
            checkpoint.replace(stale)
            log.warning(
                "%s was written with other settings (%s): moved aside to %s, training afresh",
                checkpoint,
                ", ".join(bad),
                stale,
            )
            saved = None
    save_json(inputs_file, inputs)
    return saved


def resolve_resume(
    out: Path,
    conf: Mapping[str, Any],
    store: Mapping[str, Any],
    env: DistInfo,
    *,
    resume: bool = True,
    inputs: Mapping[str, Any] | None = None,
) -> Resume:
    """Every stale-or-resume decision of a run into ``out`` (``store`` is the store's summary):

    1. With ``inputs`` (what the run starts from: the pipeline's files fingerprint and model
       conf), a ``checkpoint.pt`` written with other settings (a :data:`RESULT_KEYS
       <vprscale.deep.train.conf.RESULT_KEYS>` key) or other inputs (``train_inputs.json``
       differs: the job reran because they changed) is moved aside to ``checkpoint.pt.stale``,
       and ``train_inputs.json`` records ``inputs``.
    2. With ``resume``, a ``model.pt`` of other settings or another store is refused
       (``ValueError``); one of the same length means the run is finished (``finished``);
       another length continues from the checkpoint if it was kept (``train(...,
       keep_checkpoint=True)``), else trains afresh.
    3. With ``resume``, a ``checkpoint.pt`` is refused when it is no checkpoint, was written with
       other settings or another store (naming the keys), or is beyond ``iterations``. It is
       moved aside to ``checkpoint.pt.stale`` (a fresh start, with a warning) when it is the
       final checkpoint of a finished run or was written by other training code
       (:func:`_not_resumable`); else it is the one resumed (``checkpoint``).
    4. Earlier outputs are removed: ``model.pt``, or without ``resume`` every output.

    Every rank reads the same files before rank 0 writes (barriers in between under DDP).
    """
    log = RankLog(env.is_main)
    paths = {name: out / name for name in OUTPUT_FILES}
    kept = None  # the checkpoint _move_stale read and left in place (rank 0)
    if inputs is not None:
        if env.is_main:
            kept = _move_stale(out, conf, inputs, log)
        barrier(env)
    ckpt = None
    if resume and paths["model.pt"].is_file():
        state_dict, meta = read_model_file(paths["model.pt"])
        summary = meta.get("summary")
        if summary is None:
            raise ValueError(f"{paths['model.pt']}: not a trained model (no training summary)")
        bad = resume_conflicts(summary["conf"], conf) + store_conflicts(summary["store"], store)
        if bad:
            raise ValueError(
                f"{paths['model.pt']} was trained with a different {', '.join(bad)}; train into "
                "another folder or with resume=False"
            )
        if summary["iterations"] == conf["iterations"]:
            return Resume(finished=(state_dict, meta))
        # another length: continue (or stop) from the last checkpoint
    if resume and paths["checkpoint.pt"].is_file():
        ckpt = kept or read_checkpoint(paths["checkpoint.pt"], log if env.is_main else None)
    if ckpt is not None:
        if ckpt.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{paths['checkpoint.pt']}: not a vprscale.deep.train checkpoint")
        bad = resume_conflicts(ckpt["conf"], conf) + store_conflicts(ckpt["store"], store)
        if bad:
            changes = ", ".join(
                f"{k}: {ckpt['conf'].get(k)!r} -> {conf[k]!r}" for k in bad if k in conf
            )
            raise ValueError(
                f"cannot resume {paths['checkpoint.pt']}: it was written with a different "
                f"{', '.join(bad)} ({changes}); train into another folder or with resume=False"
            )
        if ckpt["iteration"] > conf["iterations"]:
            raise ValueError(
                f"cannot resume {paths['checkpoint.pt']}: it is at iteration "
                f"{ckpt['iteration']}, beyond train.iterations {conf['iterations']}"
            )
    why = _not_resumable(ckpt, conf) if ckpt is not None else None
    barrier(env)
    if env.is_main:
        if why:
            stale = paths["checkpoint.pt"].with_name("checkpoint.pt.stale")
            paths["checkpoint.pt"].replace(stale)
            log.warning(
                "%s %s: moved aside to %s, training afresh", paths["checkpoint.pt"], why, stale
            )
        for name in ["model.pt"] if resume else OUTPUT_FILES:
            paths[name].unlink(missing_ok=True)
    barrier(env)
    return Resume(checkpoint=None if why else ckpt)


def read_checkpoint(path: Path, log: RankLog | None) -> dict | None:
    """A checkpoint, or None when it cannot be read (killed while writing, disk full, a bad
    copy): then, with ``log`` (rank 0), it is moved aside to ``checkpoint.pt.unreadable``, never
    deleted, and the run starts afresh with a warning. It is neither an input nor an output of
    the workflow, so nothing else would ever clear it."""
    try:
        return load_torch(path, "checkpoint")
    except FileNotFoundError:  # under DDP: rank 0 moved it aside meanwhile
        return None
    except DamagedFileError as err:
        if log is not None:
            aside = path.with_name(path.name + ".unreadable")
            path.replace(aside)
            reason = str(err).split("; the file is")[0]
            log.warning("%s: moved aside to %s, training afresh", reason, aside)
        return None


def _not_resumable(ckpt: Mapping[str, Any], conf: Mapping[str, Any]) -> str | None:
    """Why a checkpoint of the same settings must still not be resumed, or None: a checkpoint
    is crash recovery, so the final one of a finished run (its model.pt deleted, or a retrain
    forced) is not, and neither is one written by other training code (:func:`training_code`)."""
    if ckpt["iteration"] == conf["iterations"]:
        return (
            "is the final checkpoint of a finished run (its model.pt was deleted or a retrain "
            "forced)"
        )
    if ckpt.get("code") != training_code():
        return "was written by other training code (vprscale.deep.train.checkpoint.training_code)"
    return None
