"""AlexNet-style place classifiers of Chen et al. (ICRA 2017) and their CaffeNet/PlaceNet baselines.

Each network is a plain :class:`torch.nn.Module` built from a small layer list (:data:`AMOSNET`,
:data:`CAFFENET`) that follows the Caffe prototxt layer by layer. Every Caffe layer is one named
submodule with the Caffe layer's name (``conv1``, ``relu1``, ``pool1``, ``norm1``, …, ``fc8``), so
a state dict reads ``conv1.weight`` … ``fc8.bias`` and loading Caffe weights
(:func:`vprscale.deep.nets.caffemodel.load_caffe_weights`) is a name-and-shape check.

Sources read (layer by layer):

- AMOSNet / HybridNet: the authors' ``deploy.prototxt`` as distributed with VPR-Bench
  (``VPR_Techniques/HybridNet/deploy.prototxt``, net name "troNet"). AMOSNet's own prototxt is
  not in the public copies we could read; the paper describes AMOSNet and HybridNet as the same
  architecture, and the public PyTorch port of ``AmosNet.caffemodel`` (PlaceRec's
  ``AmosNetModel``) has exactly these layers, names and shapes, so both use one layer list.
- CaffeNet: BVLC ``models/bvlc_reference_caffenet/deploy.prototxt`` and ``train_val.prototxt``.
- PlaceNet: the Places205-AlexNet of Zhou et al. (NIPS 2014), ``places205CNN_deploy.prototxt``
  (in Caffe's oldest, V0, format): layer for layer CaffeNet's, with the same fillers, and a
  205-way fc8.

AMOSNet/HybridNet as the prototxt has them, and where it differs from the usual summary
("conv1 … conv6, pool, fc7, fc8"):

====================  =============================================================  ========
layer                 prototxt                                                       output
====================  =============================================================  ========
conv1                 96 @ 11x11, stride 4, ReLU                                     55x55
pool1, norm1          max 3/2, then LRN(5, 1e-4, 0.75) (pool *before* norm)         27x27
conv2                 256 @ 5x5, pad 2, group 2, ReLU                                27x27
pool2, norm2          max 3/2, then LRN                                              13x13
conv3                 384 @ 3x3, pad 1, **no group**, ReLU                           13x13
conv4, conv5, conv6   384 / 256 / 256 @ 3x3, pad 1, group 2, each with ReLU          13x13
pool6                 max 3/2                                                        6x6
fc7                   4096, ReLU, dropout 0.5 (there is **no fc6**)                  4096
fc8                   one output per place (2543), then Softmax (deploy only)        2543
====================  =============================================================  ========

Points where the prototxt differs from, or adds to, the summary we were given:

1. The inner-product layers are named ``fc7_new`` and ``fc8_new`` in the prototxt (and so in
   ``AmosNet.caffemodel`` / ``HybridNet.caffemodel``). Our modules are ``fc7``/``fc8`` (the paper's
   and the tables' layer names); the Caffe names are recorded as aliases
   (:attr:`AlexNetStyle.caffe_names`) that the weight loader accepts.
2. Per-layer learning-rate multipliers (weight, bias): conv1 (1, 2), conv2–conv5 (2, 4),
   conv6 and fc7 (4, 8), fc8 (3, 6); bias decay_mult 0 everywhere. Recorded in the layer list
   (``lr_mult``) for the trainer; CaffeNet's are (1, 2) everywhere.
3. Fillers: gaussian std 0.01 for every conv and also for fc8 (not the 0.005 of fc7); bias
   constant 0 for conv1, conv3 and fc8, 1 for conv2, conv4, conv5, conv6 and fc7.
4. The deploy net ends in a Softmax ("prob"); we return fc8's logits (a classifier's loss takes
   logits), and :func:`extract_features` reports fc8 pre-softmax.
5. The deploy input is 10x3x227x227 (BGR, mean image subtracted; see
   :mod:`vprscale.deep.nets.preprocess`).
6. Pooling: the prototxt gives kernel 3 stride 2 and no rounding; Caffe always rounds pooled
   sizes *up*, so we use ``ceil_mode=True``. At 227 the sizes are 227 → 55 → 27 → 13 → 6 with
   either rounding; at other input sizes only ceil matches Caffe.

CaffeNet (and PlaceNet) differ from AlexNet as published in pooling *before* LRN (AlexNet
normalises first); they have conv1–conv5 (conv3 without groups), pool5, fc6 4096, fc7 4096
(each ReLU + dropout 0.5) and fc8 (1000 ImageNet / 205 Places205 classes).

Decisions:

- **LRN**: :class:`torch.nn.LocalResponseNorm` ``(5, alpha=1e-4, beta=0.75, k=1)`` computes
  Caffe's ACROSS_CHANNELS formula exactly, ``b_c = a_c / (k + alpha/n * sum_{c' in window} a_c'^2)
  ** beta`` with a window of n channels centred on c, zero-padded at the ends (Caffe divides alpha
  by local_size too; local_size is odd, as Caffe requires); tested against a loop over Caffe's
  formula. It runs in channels-last (``model.to(memory_format=torch.channels_last)`` and the
  batch likewise), keeps that format, and gives the same outputs as the default format (tested).
  Channels-last is the faster format for inference here (about 1.4x at 227, batch 50, 2 CPU
  threads); in training the two formats are about equal on this CPU.
- **Initialisation**: ``init="caffe"`` (default) uses each prototxt's fillers (point 3 above; for
  CaffeNet/PlaceNet the original BVLC ``train_val.prototxt``: gaussian 0.01 convs and fc8, 0.005
  fc6/fc7, bias 0 for conv1, conv3, fc8 and 1 for the others; BVLC later changed those biases to
  0.4/0.1). ``init="kaiming"`` is the documented modern alternative (He-normal fan-out for convs,
  normal 0.01 for fc layers, all biases 0) for short runs; a reproduction uses "caffe".
- **input_size** (crop side, default 227) is a constructor argument; the first fc layer's
  in-features come from a dry forward of the convolutional part, so smaller crops train too.
- **Flattening** before the first fc layer is in (C, H, W) order, as Caffe's InnerProduct reads a
  blob, also for a channels-last tensor (``torch.flatten`` follows the logical order), so Caffe fc
  weights load unchanged.
- Dropout is :class:`torch.nn.Dropout`: active in ``train()`` mode only.
- **Means** (``NetworkSpec.mean``, B, G, R, 0-255): the ImageNet mean
  :data:`IMAGENET_MEAN_BGR` for CaffeNet and for AMOSNet/HybridNet (HybridNet starts from
  CaffeNet's weights; the authors' own files subtract a mean image of their training set,
  ``amosnet_mean.npy``/``hybridnet_mean.npy`` (3x256x256), which
  :mod:`vprscale.deep.nets.preprocess` accepts as ``mean=``), the Places205 mean
  :data:`PLACES205_MEAN_BGR` for PlaceNet.

Feature layers (:func:`network_layers`), in order: AMOSNet/HybridNet ``conv3, conv4, conv5,
conv6, fc7, fc8``; CaffeNet/PlaceNet ``conv3, conv4, conv5, fc6, fc7, fc8``. The paper's tables
have one column set ``conv3 … conv6, fc7, fc8`` for all four networks: its "Conv6" column is
fc6 for CaffeNet/PlaceNet (:data:`PAPER_LAYER_NAME`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

# ---- the layer list -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Conv:
    """A Caffe Convolution layer; ``std``/``bias`` are its gaussian/constant fillers."""

    name: str
    out: int
    kernel: int
    stride: int = 1
    pad: int = 0
    group: int = 1
    std: float = 0.01
    bias: float = 0.0
    lr_mult: tuple[float, float] = (1.0, 2.0)
    caffe_name: str | None = None  # the layer's name in the weight files, when it differs


@dataclass(frozen=True)
class FC:
    """A Caffe InnerProduct layer; ``out=None`` means one output per class."""

    name: str
    out: int | None
    std: float = 0.005
    bias: float = 0.0
    lr_mult: tuple[float, float] = (1.0, 2.0)
    caffe_name: str | None = None


@dataclass(frozen=True)
class ReLU:
    name: str


@dataclass(frozen=True)
class Pool:
    """Max pooling, rounded up as Caffe does."""

    name: str
    kernel: int = 3
    stride: int = 2


@dataclass(frozen=True)
class LRN:
    """Caffe LRN across channels: ``x / (k + alpha/size * sum of squares) ** beta``."""

    name: str
    size: int = 5
    alpha: float = 1e-4
    beta: float = 0.75
    k: float = 1.0


@dataclass(frozen=True)
class Dropout:
    name: str
    p: float = 0.5


Layer = Conv | FC | ReLU | Pool | LRN | Dropout

# AMOSNet / HybridNet: VPR-Bench's HybridNet/deploy.prototxt, layer by layer.
AMOSNET: tuple[Layer, ...] = (
    Conv("conv1", 96, 11, stride=4, bias=0.0, lr_mult=(1, 2)),
    ReLU("relu1"),
    Pool("pool1"),
    LRN("norm1"),
    Conv("conv2", 256, 5, pad=2, group=2, bias=1.0, lr_mult=(2, 4)),
    ReLU("relu2"),
    Pool("pool2"),
    LRN("norm2"),
    Conv("conv3", 384, 3, pad=1, bias=0.0, lr_mult=(2, 4)),
    ReLU("relu3"),
    Conv("conv4", 384, 3, pad=1, group=2, bias=1.0, lr_mult=(2, 4)),
    ReLU("relu4"),
    Conv("conv5", 256, 3, pad=1, group=2, bias=1.0, lr_mult=(2, 4)),
    ReLU("relu5"),
    Conv("conv6", 256, 3, pad=1, group=2, bias=1.0, lr_mult=(4, 8)),
    ReLU("relu6"),
    Pool("pool6"),
    FC("fc7", 4096, std=0.005, bias=1.0, lr_mult=(4, 8), caffe_name="fc7_new"),
    ReLU("relu7"),
    Dropout("drop7"),
    FC("fc8", None, std=0.01, bias=0.0, lr_mult=(3, 6), caffe_name="fc8_new"),
)

# CaffeNet / PlaceNet: BVLC bvlc_reference_caffenet deploy.prototxt, fillers of its train_val.
CAFFENET: tuple[Layer, ...] = (
    Conv("conv1", 96, 11, stride=4, bias=0.0),
    ReLU("relu1"),
    Pool("pool1"),
    LRN("norm1"),
    Conv("conv2", 256, 5, pad=2, group=2, bias=1.0),
    ReLU("relu2"),
    Pool("pool2"),
    LRN("norm2"),
    Conv("conv3", 384, 3, pad=1, bias=0.0),
    ReLU("relu3"),
    Conv("conv4", 384, 3, pad=1, group=2, bias=1.0),
    ReLU("relu4"),
    Conv("conv5", 256, 3, pad=1, group=2, bias=1.0),
    ReLU("relu5"),
    Pool("pool5"),
    FC("fc6", 4096, std=0.005, bias=1.0),
    ReLU("relu6"),
    Dropout("drop6"),
    FC("fc7", 4096, std=0.005, bias=1.0),
    ReLU("relu7"),
    Dropout("drop7"),
    FC("fc8", None, std=0.01, bias=0.0),
)

INIT_SCHEMES = ("caffe", "kaiming")


# Standard deviation of a mean-subtracted 0-255 pixel in natural images (init "kaiming").
PIXEL_STD = 60.0


def _init_layer(spec: Conv | FC, module: nn.Module, init: str) -> None:
    with torch.no_grad():
        if init == "caffe":  # the prototxt's gaussian weight and constant bias fillers
            nn.init.normal_(module.weight, 0.0, spec.std)
            nn.init.constant_(module.bias, spec.bias)
        elif init == "kaiming":
            # Convolutions: He et al. (fan-in, ReLU gain), for unit-variance inputs: a network
            # built with init "kaiming" scales its input by 1/PIXEL_STD first (input_scale), so
            # every conv map stays O(1) instead of shrinking layer by layer as with the
            # prototxt's fixed 0.01 (which leaves a from-scratch AMOSNet at chance for its first
            # thousands of iterations). Fully connected layers keep the prototxt's small
            # gaussians, so the classifier's steps stay small; biases start at 0.
            if isinstance(spec, Conv):
                nn.init.kaiming_normal_(module.weight, mode="fan_in", nonlinearity="relu")
            else:
                nn.init.normal_(module.weight, 0.0, spec.std)
            nn.init.zeros_(module.bias)
        else:
            raise ValueError(f"unknown init {init!r}; expected one of {', '.join(INIT_SCHEMES)}")


# ---- the module ---------------------------------------------------------------------------------


def _uninitialised(cls: type[nn.Module], *args: Any, **kwargs: Any) -> nn.Module:
    """``cls(*args, **kwargs)`` with uninitialised parameters (``_init_layer`` fills them): built
    on the meta device, then given empty CPU tensors. Like ``torch.nn.utils.skip_init``, without
    its ``to_empty`` (whose first call imports torch.fx's symbolic shapes: 0.8 s per process)."""
    module = cls(*args, device="meta", **kwargs)
    for name, param in list(module.named_parameters(recurse=False)):
        setattr(module, name, nn.Parameter(torch.empty(param.shape, dtype=param.dtype)))
    return module


class InputScale(nn.Module):
    """Multiply the input by a constant (Caffe's ``transform_param.scale``); no parameters."""

    def __init__(self, scale: float) -> None:
        super().__init__()
        self.scale = float(scale)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.scale

    def extra_repr(self) -> str:
        return f"scale={self.scale:g}"


class AlexNetStyle(nn.Module):
    """A Caffe-style feed-forward network: one named submodule per prototxt layer, run in order.

    ``forward`` returns fc8's logits (N, num_classes) for a batch (N, 3, input_size, input_size)
    of Caffe-preprocessed images (BGR, mean subtracted). ``conf`` (``name``, ``num_classes``,
    ``input_size``) rebuilds the same network with :func:`build_network` (store it with a
    checkpoint). ``taps`` maps each layer a feature can be read from to the submodule after which
    Caffe's blob of that name holds it (conv/fc layers: after their in-place ReLU).
    """

    def __init__(
        self,
        layers: Sequence[Layer],
        num_classes: int,
        input_size: int = 227,
        name: str = "alexnet",
        init: str = "caffe",
        input_scale: float | None = None,
    ) -> None:
        super().__init__()
        num_classes, input_size = int(num_classes), int(input_size)
        if input_scale is None:
            input_scale = 1.0 / PIXEL_STD if init == "kaiming" else 1.0
        if num_classes < 1:
            raise ValueError(f"{name}: num_classes must be at least 1, got {num_classes}")
        if init not in (*INIT_SCHEMES, "none"):
            raise ValueError(
                f"{name}: unknown init {init!r}; expected one of {', '.join(INIT_SCHEMES)}"
            )
        self.conf: dict[str, Any] = {
            "name": name,
            "num_classes": num_classes,
            "input_size": input_size,
            "input_scale": float(input_scale),
        }
        if input_scale != 1.0:  # a constant first step (no parameters): x * input_scale
            self.add_module("scale", InputScale(float(input_scale)))
        self.layer_specs: dict[str, Layer] = {}
        self.caffe_names: dict[str, str] = {}
        self.taps: dict[str, str] = {}
        channels = 3
        flat: int | None = None
        for i, spec in enumerate(layers):
            if spec.name in self.layer_specs:
                raise ValueError(f"{name}: layer name {spec.name!r} used twice")
            if isinstance(spec, Conv):
                # _init_layer below initialises every conv/fc layer once
                module: nn.Module = _uninitialised(
                    nn.Conv2d,
                    channels,
                    spec.out,
                    spec.kernel,
                    spec.stride,
                    spec.pad,
                    groups=spec.group,
                )
                channels = spec.out
            elif isinstance(spec, FC):
                if flat is None:  # first fc layer: flatten what the conv part gives at input_size
                    flat = self._conv_output_size(input_size)
                    self.add_module("flatten", nn.Flatten(1))
                out = num_classes if spec.out is None else spec.out
                module = _uninitialised(nn.Linear, flat, out)
                flat = out
            elif isinstance(spec, ReLU):
                module = nn.ReLU(inplace=True)
            elif isinstance(spec, Pool):
                module = nn.MaxPool2d(spec.kernel, spec.stride, ceil_mode=True)
            elif isinstance(spec, LRN):
                module = nn.LocalResponseNorm(spec.size, spec.alpha, spec.beta, spec.k)
            elif isinstance(spec, Dropout):
                module = nn.Dropout(spec.p)
            else:  # pragma: no cover - the Layer union is closed
                raise TypeError(f"{name}: unknown layer spec {spec!r}")
            self.add_module(spec.name, module)
            self.layer_specs[spec.name] = spec
            if isinstance(spec, Conv | FC):
                if init == "none":  # weights to be loaded next (load_model): zeros, cheaply
                    with torch.no_grad():
                        module.weight.zero_()
                        module.bias.zero_()
                else:  # before the dry forward: no garbage weights
                    _init_layer(spec, module, init)
                follows_relu = i + 1 < len(layers) and isinstance(layers[i + 1], ReLU)
                self.taps[spec.name] = layers[i + 1].name if follows_relu else spec.name
                if spec.caffe_name:
                    self.caffe_names[spec.name] = spec.caffe_name
            elif not isinstance(spec, ReLU | Dropout):
                self.taps[spec.name] = spec.name
        if flat is None:
            raise ValueError(f"{name}: the layer list has no fc layer")

    # The conv part, run on a dummy image, gives the first fc layer's in-features.
    def _conv_output_size(self, input_size: int) -> int:
        x = torch.zeros(1, 3, input_size, input_size)
        try:
            with torch.no_grad():
                for module in self.children():
                    x = module(x)
        except RuntimeError as err:
            raise ValueError(
                f"{self.conf['name']}: input_size {input_size} is too small for the "
                f"convolutional layers ({err})"
            ) from None
        return int(x[0].numel())

    @property
    def name(self) -> str:
        return self.conf["name"]

    @property
    def num_classes(self) -> int:
        return self.conf["num_classes"]

    @property
    def input_size(self) -> int:
        return self.conf["input_size"]

    def param_layers(self) -> list[str]:
        """The conv and fc layers, in order (those a weight file holds)."""
        return [n for n, s in self.layer_specs.items() if isinstance(s, Conv | FC)]

    def reset_parameters(self, init: str = "caffe") -> None:
        """Re-initialise every conv/fc layer: the prototxt's fillers, or ``"kaiming"``."""
        for layer in self.param_layers():
            _init_layer(self.layer_specs[layer], getattr(self, layer), init)

    def lr_mults(self) -> dict[str, tuple[float, float]]:
        """Per-layer (weight, bias) learning-rate multipliers of the prototxt."""
        return {n: tuple(self.layer_specs[n].lr_mult) for n in self.param_layers()}

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for module in self.children():
            x = module(x)
        return x

    def extra_repr(self) -> str:
        c = self.conf
        return f"name={c['name']}, num_classes={c['num_classes']}, input_size={c['input_size']}"
