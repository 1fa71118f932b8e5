"""Per-layer features from one forward pass, and the check that a state dict fits a network."""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from typing import Any

import torch
from torch import nn

# ---- the layer list -----------------------------------------------------------------------------


# ---- features -----------------------------------------------------------------------------------


def _taps(model: nn.Module) -> dict[str, str]:
    taps = getattr(model, "taps", None)
    if not isinstance(taps, Mapping):
        raise TypeError(
            f"extract_features needs a vprscale network (with .taps), got {type(model).__name__}"
        )
    return dict(taps)


def extract_features(
    model: nn.Module, batch: torch.Tensor, layers: Iterable[str]
) -> dict[str, torch.Tensor]:
    """Every requested layer's activations from ONE forward pass that stops after the last one.

    ``batch``: (N, 3, H, W) preprocessed images (H = W = the network's input size when an fc
    layer is requested). Values are those of Caffe's blob of the same name: conv and fc layers
    after their in-place ReLU (fc7 after ReLU, before dropout, which is off in eval mode), fc8
    the logits before softmax; pool/norm layers can be requested too. Shapes: conv (N, C, H, W),
    fc (N, D); returned contiguous in the default memory format, in the order requested.
    The model is put in eval mode for the pass (and restored afterwards); the pass runs under
    :func:`torch.inference_mode`.
    """
    taps = _taps(model)
    wanted = list(dict.fromkeys([layers] if isinstance(layers, str) else layers))
    if not wanted:
        raise ValueError("extract_features: no layers requested")
    unknown = [x for x in wanted if x not in taps]
    if unknown:
        name = getattr(model, "conf", {}).get("name", type(model).__name__)
        raise ValueError(
            f"{name} has no layer {', '.join(map(repr, unknown))}; its layers: {', '.join(taps)}"
        )
    if batch.ndim != 4 or batch.shape[1] != 3:
        raise ValueError(f"expected a batch (N, 3, H, W), got shape {tuple(batch.shape)}")
    children = dict(model.named_children())
    order = list(children)
    stop_at = max(order.index(taps[x]) for x in wanted)
    size = getattr(model, "conf", {}).get("input_size")
    needs_fc = "flatten" in children and order.index("flatten") <= stop_at
    if needs_fc and size is not None and tuple(batch.shape[2:]) != (size, size):
        raise ValueError(
            f"{model.conf['name']} was built for {size}x{size} inputs, got "
            f"{batch.shape[2]}x{batch.shape[3]} (fc layers need the input size)"
        )
    by_tap: dict[str, list[str]] = {}
    for layer in wanted:
        by_tap.setdefault(taps[layer], []).append(layer)
    out: dict[str, torch.Tensor] = {}
    was_training = model.training
    model.eval()
    try:
        with torch.inference_mode():
            x = batch
            for name in order[: stop_at + 1]:
                x = children[name](x)
                for layer in by_tap.get(name, ()):
                    # a copy in the default format: no later in-place op can change it
                    out[layer] = x.clone(memory_format=torch.contiguous_format)
    finally:
        model.train(was_training)
    return {layer: out[layer] for layer in wanted}


# ---- checkpoints --------------------------------------------------------------------------------


def check_checkpoint_fits(
    model: nn.Module, state_dict: Mapping[str, Any], source: str | os.PathLike = "checkpoint"
) -> None:
    """Raise ValueError unless ``state_dict`` has exactly ``model``'s tensors and shapes.

    The message names the source, the network, the first layer that differs and both shapes,
    e.g. ``model.pt does not fit amosnet (2543 classes, input 227): fc8.weight has shape
    (10, 4096) in the checkpoint but (2543, 4096) in the network``.
    """
    own = model.state_dict()
    conf = getattr(model, "conf", None)
    what = (
        f"{conf['name']} ({conf['num_classes']} classes, input {conf['input_size']})"
        if conf
        else type(model).__name__
    )
    head = f"{source} does not fit {what}"
    if not isinstance(state_dict, Mapping):
        raise ValueError(f"{head}: not a state dict ({type(state_dict).__name__})")

    def shape(value: Any) -> tuple[int, ...] | None:
        return tuple(value.shape) if hasattr(value, "shape") else None

    for key, value in own.items():
        if key not in state_dict:
            raise ValueError(
                f"{head}: {key} (shape {tuple(value.shape)} in the network) is missing from the "
                "checkpoint (another architecture?)"
            )
        theirs = shape(state_dict[key])
        if theirs != tuple(value.shape):
            raise ValueError(
                f"{head}: {key} has shape {theirs} in the checkpoint but {tuple(value.shape)} "
                "in the network"
            )
    extra = [k for k in state_dict if k not in own]
    if extra:
        key = extra[0]
        raise ValueError(
            f"{head}: the checkpoint has {key} (shape {shape(state_dict[key])}), which the "
            "network does not have (another architecture?)"
        )
