"""The network registry: name -> architecture, class count, mean, weight files and notes
(AMOSNet, HybridNet, CaffeNet, PlaceNet), built on :mod:`vprscale.deep.nets.alexnet`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from torch import nn

# ---- the layer list -----------------------------------------------------------------------------
from vprscale.deep.nets.alexnet import AMOSNET, CAFFENET, AlexNetStyle, Layer

# ---- registry -----------------------------------------------------------------------------------

# ImageNet mean (ilsvrc_2012_mean.npy averaged over pixels), B, G, R, 0-255.
IMAGENET_MEAN_BGR = (104.00699, 116.66877, 122.67892)
# Places205 mean, B, G, R, as published with the Places205 CNNs (places205CNN_mean.binaryproto).
PLACES205_MEAN_BGR = (105.487823486, 113.741088867, 116.060394287)


@dataclass(frozen=True)
class NetworkSpec:
    """One registered network: its constructor and default conf.

    ``mean`` is the per-channel B, G, R mean its preprocessing subtracts; ``feature_layers`` the
    layers features are extracted from, in order; ``family`` the architecture family.
    """

    name: str
    family: str
    layers: tuple[Layer, ...]
    num_classes: int
    mean: tuple[float, float, float]
    feature_layers: tuple[str, ...]
    description: str
    source: str
    constructor: Callable[..., nn.Module] = AlexNetStyle
    notes: str = ""
    default_input_size: int = 227

    @property
    def default_conf(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "num_classes": self.num_classes,
            "input_size": self.default_input_size,
        }

    def build(
        self,
        num_classes: int | None = None,
        input_size: int = 227,
        init: str = "caffe",
        input_scale: float | None = None,
    ) -> nn.Module:
        n = self.num_classes if num_classes is None else num_classes
        return self.constructor(
            self.layers, n, input_size, name=self.name, init=init, input_scale=input_scale
        )


_CONV6_LAYERS = ("conv3", "conv4", "conv5", "conv6", "fc7", "fc8")
_FC6_LAYERS = ("conv3", "conv4", "conv5", "fc6", "fc7", "fc8")

NETWORKS: dict[str, NetworkSpec] = {
    "amosnet": NetworkSpec(
        name="amosnet",
        family="alexnet-conv6",
        layers=AMOSNET,
        num_classes=2543,
        mean=IMAGENET_MEAN_BGR,
        feature_layers=_CONV6_LAYERS,
        description="AMOSNet: place classifier trained from scratch on SPED (2543 webcams)",
        source="Chen et al. ICRA 2017; deploy.prototxt via VPR-Bench",
        notes="The authors subtract the mean image of their training set (amosnet_mean.npy, "
        "3x256x256); pass it as mean= to load their caffemodel. Our own training uses the "
        "ImageNet per-channel mean.",
    ),
    "hybridnet": NetworkSpec(
        name="hybridnet",
        family="alexnet-conv6",
        layers=AMOSNET,
        num_classes=2543,
        mean=IMAGENET_MEAN_BGR,
        feature_layers=_CONV6_LAYERS,
        description="HybridNet: AMOSNet's architecture, conv1-conv5 initialised from CaffeNet",
        source="Chen et al. ICRA 2017; VPR-Bench VPR_Techniques/HybridNet/deploy.prototxt",
        notes="Initialised from CaffeNet, whose weights expect the ImageNet mean; the authors' "
        "files subtract hybridnet_mean.npy (3x256x256).",
    ),
    "caffenet": NetworkSpec(
        name="caffenet",
        family="alexnet-fc6",
        layers=CAFFENET,
        num_classes=1000,
        mean=IMAGENET_MEAN_BGR,
        feature_layers=_FC6_LAYERS,
        description="CaffeNet: BVLC reference CaffeNet (AlexNet variant, pool before LRN), "
        "ImageNet 1000 classes",
        source="BVLC caffe models/bvlc_reference_caffenet/deploy.prototxt",
    ),
    "placenet": NetworkSpec(
        name="placenet",
        family="alexnet-fc6",
        layers=CAFFENET,
        num_classes=205,
        mean=PLACES205_MEAN_BGR,
        feature_layers=_FC6_LAYERS,
        description="PlaceNet: Places205-AlexNet (CaffeNet architecture), 205 scene classes",
        source="Zhou et al. NIPS 2014, places205CNN_deploy.prototxt",
    ),
}

# A network layer -> the paper's column for it (the paper's "Conv6" is fc6 on CaffeNet/PlaceNet).
PAPER_LAYER_NAME: dict[str, str] = {
    "conv3": "conv3",
    "conv4": "conv4",
    "conv5": "conv5",
    "conv6": "conv6",
    "fc6": "conv6",
    "fc7": "fc7",
    "fc8": "fc8",
}


def get_network_spec(name: str) -> NetworkSpec:
    """The registry entry of ``name``; ValueError listing the known names otherwise."""
    try:
        return NETWORKS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown network {name!r}; expected one of {', '.join(NETWORKS)}"
        ) from None


def build_network(
    name: str,
    num_classes: int | None = None,
    input_size: int = 227,
    init: str = "caffe",
    input_scale: float | None = None,
) -> nn.Module:
    """A freshly initialised network ``name`` (default class count from the registry).

    ``input_scale`` (default 1 for ``init="caffe"``, 1/:data:`PIXEL_STD` for ``"kaiming"``)
    multiplies the preprocessed input first; a model file records it in its conf.
    """
    return get_network_spec(name).build(num_classes, input_size, init, input_scale)


def network_layers(name: str) -> list[str]:
    """The layers features are extracted from, in network order."""
    return list(get_network_spec(name).feature_layers)


def network_mean(name: str) -> tuple[float, float, float]:
    """The per-channel B, G, R mean (0-255) the network's inputs have subtracted."""
    return get_network_spec(name).mean


def paper_layer_name(layer: str) -> str:
    """The paper's column name for a network layer (``fc6`` -> ``conv6``)."""
    return PAPER_LAYER_NAME.get(layer, layer)
