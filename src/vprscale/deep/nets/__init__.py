"""The networks: AMOSNet, HybridNet, CaffeNet and PlaceNet, Caffe weights, Caffe preprocessing.

- :mod:`vprscale.deep.nets.alexnet`: the architectures (one layer list per family, Caffe layer
  names) and the module built from them;
- :mod:`vprscale.deep.nets.registry`: the registry :data:`NETWORKS`, :func:`build_network`,
  :func:`network_layers`;
- :mod:`vprscale.deep.nets.features`: :func:`extract_features` (every requested layer from one
  forward pass) and :func:`check_checkpoint_fits`;
- :mod:`vprscale.deep.nets.caffemodel`: ``.caffemodel`` files read without Caffe or protobuf
  (:func:`read_caffemodel`, :func:`load_caffe_weights`);
- :mod:`vprscale.deep.nets.preprocess`: uint8 RGB images to Caffe inputs (BGR, 0-255, mean
  subtracted, 256x256, crop).
"""

from vprscale.deep.nets.alexnet import AlexNetStyle
from vprscale.deep.nets.caffemodel import (
    CaffeModelError,
    load_caffe_weights,
    read_blobproto,
    read_caffemodel,
)
from vprscale.deep.nets.features import check_checkpoint_fits, extract_features
from vprscale.deep.nets.preprocess import (
    CAFFE_MEAN_BGR,
    CaffeTransform,
    preprocess,
    preprocess_batch,
    train_transform,
    val_transform,
)
from vprscale.deep.nets.registry import (
    IMAGENET_MEAN_BGR,
    NETWORKS,
    PAPER_LAYER_NAME,
    PLACES205_MEAN_BGR,
    NetworkSpec,
    build_network,
    get_network_spec,
    network_layers,
    network_mean,
    paper_layer_name,
)

__all__ = [
    "CAFFE_MEAN_BGR",
    "IMAGENET_MEAN_BGR",
    "NETWORKS",
    "PAPER_LAYER_NAME",
    "PLACES205_MEAN_BGR",
    "AlexNetStyle",
    "CaffeModelError",
    "CaffeTransform",
    "NetworkSpec",
    "build_network",
    "check_checkpoint_fits",
    "extract_features",
    "get_network_spec",
    "load_caffe_weights",
    "network_layers",
    "network_mean",
    "paper_layer_name",
    "preprocess",
    "preprocess_batch",
    "read_blobproto",
    "read_caffemodel",
    "train_transform",
    "val_transform",
]
