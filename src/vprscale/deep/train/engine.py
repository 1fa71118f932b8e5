"""One epoch of training (:func:`train_one_epoch`), one evaluation pass (:func:`evaluate`), and
the optimiser with Caffe's multipliers (:func:`build_optimizer`), as in torchvision's
references' ``engine``."""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Mapping
from typing import Any

import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import DataLoader

from vprscale.deep.train.distributed import unwrap, world_size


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

    def add(
        self, mean_loss: torch.Tensor, logits: torch.Tensor | None, targets: torch.Tensor
    ) -> None:
        """Add a batch; ``logits`` None (an objective without class scores) counts no top-1."""
        n = targets.shape[0]
        self.loss_sum += mean_loss.detach().double() * n
        if logits is not None:
            self.correct += (logits.detach().argmax(1) == targets).sum()
        self.count += n

    def reduced(self) -> dict:
        """Sums over all ranks (``all_reduce`` under DDP) as python numbers."""
        sums = torch.stack([self.loss_sum, self.correct.double(), self.count.double()])
        if world_size() > 1:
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
    top1: bool = True,
) -> dict:
    """One pass over ``loader`` (one SGD step per batch; ``scheduler.step()`` after each).

    ``criterion`` returns the batch mean (``nn.CrossEntropyLoss()``). Under DDP, with
    ``global_batch`` given, each rank's loss is scaled by ``n_rank * world / global_batch`` so the
    averaged gradient is that of the global batch mean even when ranks hold unequal shares.
    ``amp_dtype`` autocasts the forward pass (CUDA); ``scaler`` scales fp16 losses.
    ``on_step(iteration, stats)`` is called after each step with the number of iterations done;
    ``stats`` carries partial sums of an interrupted epoch in. ``num_classes`` checks the model's
    output width on the first batch. ``top1`` False: the model's outputs are no class scores
    (``train.loss: supcon``'s descriptors), and the returned ``top1`` is NaN. Returns
    ``{"loss", "top1"}`` over the whole epoch (all ranks, including carried-in sums), ``lr``
    (the weights' lr of the last step), ``iteration`` (iterations done at the end), and this
    call's global ``images``, ``seconds`` (wall clock of the loop including data loading,
    excluding ``on_step``) and ``images_per_s``.
    """
    model.train()
    stats = stats if stats is not None else EpochStats(device)
    world = world_size()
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
        stats.add(loss, logits if top1 else None, targets)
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
        "top1": sums["correct"] / count if sums["count"] and top1 else math.nan,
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
    module = unwrap(model)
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
    if world_size() > 1:
        dist.all_reduce(sums)
    module.train(was_training)
    loss_sum, correct, count = sums.tolist()
    if count == 0:
        return {"loss": math.nan, "top1": math.nan, "count": 0}
    return {"loss": loss_sum / count, "top1": correct / count, "count": int(count)}
