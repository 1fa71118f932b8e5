"""The training objectives: the paper's softmax over places, and a supervised contrastive one.

``train.loss: softmax`` (the paper's, and AMOSNet's and HybridNet's): the network's fc8 logits
and cross-entropy over the store's classes (one class a camera).

``train.loss: supcon`` (not the paper's; a model trained so has a name of its own, never
AMOSNet's or HybridNet's rows): the supervised contrastive loss of Khosla et al. (NeurIPS 2020)
over place descriptors. The network runs up to ``supcon.layer`` (conv5), the map is pooled as
the benchmark pools it (the paper's multi-scale pyramid max pooling, S = 1..4, 30 cells) and
L2-normalised, and each image is pulled towards the other images of its camera in the batch and
pushed from the rest. A batch holds ``batch_size / images_per_place`` cameras with
``images_per_place`` images each (:class:`~vprscale.deep.train.data.PlaceBatchSampler`). The
softmax lets a class be the union of a day look and a night look of one camera; this loss scores
the descriptor retrieval uses, so a camera's night image has to lie near its day image. The
layers after ``supcon.layer`` get no gradient and keep their initial weights.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

LOSSES = ("softmax", "supcon")
PYRAMID = (1, 2, 3, 4)


class PlaceDescriptor(nn.Module):
    """``network`` up to ``layer`` (its tap), pyramid max pooled and L2-normalised: (N, C x 30).

    The pooling is :func:`vprscale.encoders.pooling.multiscale_pool` with adaptive cells, as
    differentiable torch ops (``adaptive_max_pool2d`` uses the same cell bounds, floor/ceil).
    """

    def __init__(self, network: nn.Module, layer: str) -> None:
        super().__init__()
        taps = dict(getattr(network, "taps", {}))
        if layer not in taps:
            raise ValueError(
                f"train.supcon.layer {layer!r} is not a layer of {type(network).__name__}; "
                f"its layers: {', '.join(taps)}"
            )
        names = [n for n, _ in network.named_children()]
        stop = names.index(taps[layer])
        if "flatten" in names and names.index("flatten") <= stop:
            raise ValueError(f"train.supcon.layer must be a conv layer, got {layer!r}")
        self.network = network
        self.layer = layer
        self._stop = stop

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for i, child in enumerate(self.network.children()):
            x = child(x)
            if i == self._stop:
                break
        cells = [F.adaptive_max_pool2d(x, s).flatten(2) for s in PYRAMID]
        d = torch.cat(cells, dim=2).flatten(1)  # channel-major, as multiscale_pool
        return F.normalize(d, dim=1)


class SupConLoss(nn.Module):
    """Supervised contrastive loss (Khosla et al. 2020, L_out): for each anchor, the mean over
    its positives (other samples of its class) of ``-log softmax`` of the positive's cosine
    similarity / ``temperature`` among all other samples; averaged over anchors that have a
    positive. ``forward(descriptors (N, D) L2-normalised, targets (N,)) -> scalar``."""

    def __init__(self, temperature: float = 0.1) -> None:
        super().__init__()
        self.temperature = float(temperature)

    def forward(self, z: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        n = z.shape[0]
        z = z.float()
        sim = z @ z.T / self.temperature
        self_mask = torch.eye(n, dtype=torch.bool, device=z.device)
        sim = sim.masked_fill(self_mask, float("-inf"))
        log_prob = sim - torch.logsumexp(sim, dim=1, keepdim=True)
        positive = (targets[:, None] == targets[None, :]) & ~self_mask
        count = positive.sum(1)
        has = count > 0
        if not bool(has.any()):
            raise ValueError("supcon: no sample of the batch has a positive (same class)")
        pos_sum = log_prob.masked_fill(~positive, 0.0).sum(1)
        return -(pos_sum[has] / count[has]).mean()


def build_objective(conf: Mapping[str, Any], module: nn.Module) -> tuple[nn.Module, nn.Module]:
    """``(what the loop calls on a batch, criterion)`` of ``conf["loss"]``: the network and
    cross-entropy, or its :class:`PlaceDescriptor` and :class:`SupConLoss`."""
    if conf["loss"] == "softmax":
        return module, nn.CrossEntropyLoss()
    sc = conf["supcon"]
    return PlaceDescriptor(module, sc["layer"]), SupConLoss(sc["temperature"])
