"""Caffe's input preprocessing for the AlexNet-style networks, on uint8 RGB images.

What Caffe does for these networks (``convert_imageset --resize_height 256 --resize_width 256``,
then the data layer's ``transform_param { crop_size: 227 mean_file/mean_value mirror }``), and so
what we do, per image (uint8 RGB (H, W, 3), as :func:`vprscale.io.read_image` returns it):

1. resize to 256x256 with bilinear interpolation (``cv2.INTER_LINEAR``, OpenCV's and so
   convert_imageset's default; the aspect ratio is not kept). An image that is already 256x256 is
   used as it is: curated stores are resized once at curation, and workers must not resize again;
2. crop ``input_size`` x ``input_size`` (227): the centre for evaluation and feature extraction
   (offset ``(256 - 227) // 2`` = 14, as Caffe's TEST phase), a uniformly random position for
   training;
3. channels to B, G, R, values as float 0-255, the mean subtracted: per channel (the ImageNet mean
   :data:`CAFFE_MEAN_BGR` by default, or each network's, :func:`vprscale.deep.nets.network_mean`),
   or a
   (3, 256, 256) B, G, R mean image (a ``.binaryproto`` mean file read with
   :func:`vprscale.deep.nets.caffemodel.read_blobproto`, or the authors' ``amosnet_mean.npy``),
   cropped
   at the same place as the image, as Caffe's ``mean_file`` is;
4. for training, a random horizontal mirror (after the mean, as Caffe mirrors);
5. a (3, input_size, input_size) float32 tensor (a batch: (N, 3, s, s)).

Random draws (crop row, crop column, mirror, in that order, like Caffe's DataTransformer) come
from a passed :class:`numpy.random.Generator` or :class:`torch.Generator`, so the same seed gives
the same crops; without one they come from torch's global generator, which a DataLoader seeds per
worker from the main process's seed.

Before step 2, an optional per-image *front end* (``input_norm``, :data:`INPUT_NORMS`) maps the
resized uint8 image to another uint8 image, computed from that image alone and in the same way
for training, references and queries: ``none`` (Caffe's, the default), ``standardise`` (each
channel to mean 128 and the image's grey standard deviation to 48), ``histeq`` (grey histogram
equalisation, three equal channels), ``clahe`` (CLAHE on the L* channel of CIELAB) or ``lcn``
(local contrast normalisation of the grey image: a slight noise blur, then each pixel less its
Gaussian neighbourhood's mean over that neighbourhood's standard deviation, the neighbourhood
fields computed at a lower resolution; three equal channels; see :data:`LCN_SIGMA_FRACTION`) or
``lcn_colour`` (that normalised grey as CIELAB's L*, with the image's own a* and b*: lcn that
keeps the colours).
For
training, photometric augmentation (``photometric``, :class:`Photometric`) draws a random gamma,
contrast, brightness and per-channel gain first, as the common training recipes' colour jitter.

The crop, channel swap and mean are applied to the 227x227 crop only, never to the whole image.
pycaffe's ``caffe.io.Transformer`` (used by VPR-Bench's scripts) instead resizes straight to the
network input (227x227, no crop) with skimage's bilinear resize; the difference is the 256/crop
step, which is what the networks were trained with.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from vprscale.deep.nets.registry import IMAGENET_MEAN_BGR, PLACES205_MEAN_BGR, network_mean

__all__ = [
    "CAFFE_MEAN_BGR",
    "PLACES205_MEAN_BGR",
    "RESIZE",
    "INPUT_NORMS",
    "CaffeTransform",
    "Photometric",
    "normalise_input",
    "preprocess",
    "preprocess_batch",
    "resize_for_caffe",
    "train_transform",
    "val_transform",
]

CAFFE_MEAN_BGR = IMAGENET_MEAN_BGR  # B, G, R = 104.00699, 116.66877, 122.67892
RESIZE = 256

Rng = np.random.Generator | torch.Generator | None

GREY_WEIGHTS_RGB = (0.299, 0.587, 0.114)  # ITU-R BT.601 luma, as cv2's RGB2GRAY
INPUT_NORMS = ("none", "standardise", "histeq", "clahe", "lcn", "lcn_colour")
STANDARD_STD = 48.0  # the grey standard deviation of a ``standardise``d image (0-255 scale)
# lcn: local contrast normalisation of the grey image (Jarrett et al., ICCV 2009; Pinto et al.),
# scales relative to the image side so that it does the same at any resize: noise blur
# side/137 px (1 px at the 137-px resize of a 127 crop), neighbourhood sigma side/16 px, and a
# floor of LCN_FLOOR grey levels on the local standard deviation (flat and dark regions are not
# amplified into noise). Chosen on the held-out places of the synthetic archive (issue 14).
LCN_SIGMA_FRACTION = 1 / 16
LCN_BLUR_FRACTION = 1 / 137
LCN_FLOOR = 2.0


def normalise_input(image: np.ndarray, norm: str = "none") -> np.ndarray:
    """The per-image front end ``norm`` (:data:`INPUT_NORMS`) of a uint8 RGB image (see module)."""
    if norm == "none":
        return image
    import cv2

    if norm == "standardise":
        x = image.astype(np.float32)
        grey = x.mean(axis=2)
        std = max(float(grey.std()), 1.0)
        x -= x.reshape(-1, 3).mean(axis=0)
        x *= STANDARD_STD / std
        x += 128.0
        return np.clip(x + 0.5, 0, 255).astype(np.uint8)
    if norm == "histeq":
        grey = cv2.equalizeHist(cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY))
        return np.repeat(grey[:, :, None], 3, axis=2)
    if norm in ("lcn", "lcn_colour"):
        side = min(image.shape[:2])
        grey = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY).astype(np.float32)
        grey = cv2.GaussianBlur(grey, (0, 0), side * LCN_BLUR_FRACTION)
        sigma = side * LCN_SIGMA_FRACTION
        centred = grey - _smooth(grey, sigma)
        spread = np.sqrt(_smooth(centred * centred, sigma))
        out = centred / np.maximum(spread, LCN_FLOOR) * STANDARD_STD + 128.0
        out = np.clip(out + 0.5, 0, 255).astype(np.uint8)
        if norm == "lcn":
            return np.repeat(out[:, :, None], 3, axis=2)
        # lcn_colour: the normalised grey as CIELAB's L*, the image's own a*, b* kept
        lab = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2LAB)
        lab[:, :, 0] = out
        return cv2.cvtColor(lab, cv2.COLOR_LAB2RGB)
    if norm == "clahe":
        lab = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2LAB)
        clahe = cv2.createCLAHE(clipLimit=2.0, tileGridSize=(8, 8))
        lab[:, :, 0] = clahe.apply(np.ascontiguousarray(lab[:, :, 0]))
        return cv2.cvtColor(lab, cv2.COLOR_LAB2RGB)
    raise ValueError(f"input_norm must be one of {', '.join(INPUT_NORMS)}, got {norm!r}")


def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """A Gaussian blur of ``sigma`` px computed at 1/k of the resolution (k = sigma // 2, so the
    small image's sigma is at least 2 px) and upsampled bilinearly: the same smooth field as a
    full-resolution blur for a fifth of the cost (the training loader applies it per sample)."""
    import cv2

    k = max(1, int(sigma // 2))
    if k == 1:
        return cv2.GaussianBlur(x, (0, 0), sigma)
    h, w = x.shape
    small = cv2.resize(x, (max(1, w // k), max(1, h // k)), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), sigma / k)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)


@dataclass(frozen=True)
class Photometric:
    """Random photometric augmentation of a uint8 RGB image (training only): gamma
    ``exp(U(-g, g))``, contrast ``1 + U(-c, c)`` about the image mean, brightness ``U(-b, b)``
    (x 255), per-channel gains ``1 + U(-k, k)``, saturation ``1 + U(-s, s)`` (each pixel's
    distance from its grey, as torchvision's ColorJitter), and, with probability
    ``greyscale``, the image made grey (SimCLR's random greyscale); all zero = off. A zero
    setting draws nothing, so settings that leave a key at zero keep the other draws."""

    gamma: float = 0.0
    contrast: float = 0.0
    brightness: float = 0.0
    colour: float = 0.0
    saturation: float = 0.0
    greyscale: float = 0.0

    @property
    def on(self) -> bool:
        settings = (self.gamma, self.contrast, self.brightness, self.colour, self.saturation)
        return any(settings) or self.greyscale > 0

    def __call__(self, image: np.ndarray, rng: Rng) -> np.ndarray:
        if not self.on:
            return image
        g = math.exp(_uniform(rng, self.gamma))
        c = 1.0 + _uniform(rng, self.contrast)
        b = 255.0 * _uniform(rng, self.brightness)
        k = np.array([1.0 + _uniform(rng, self.colour) for _ in range(3)], np.float32)
        x = (image.astype(np.float32) / 255.0) ** g * 255.0
        x = (x - x.mean()) * c + x.mean() + b
        x *= k
        sat = 1.0 + _uniform(rng, self.saturation)
        grey = self.greyscale > 0 and _unit(rng) < self.greyscale
        if sat != 1.0 or grey:
            luma = x @ np.array(GREY_WEIGHTS_RGB, np.float32)
            x = luma[..., None] + (0.0 if grey else sat) * (x - luma[..., None])
        return np.clip(x + 0.5, 0, 255).astype(np.uint8)


def _unit(rng: Rng) -> float:
    """One uniform draw in [0, 1) from a numpy or a torch generator."""
    if isinstance(rng, np.random.Generator):
        return float(rng.random())
    return float(torch.rand((1,), generator=rng).item())


def _uniform(rng: Rng, half_width: float) -> float:
    """A uniform draw in [-half_width, half_width] (no draw at all when the width is 0)."""
    if half_width == 0:
        return 0.0
    return (2.0 * _unit(rng) - 1.0) * half_width


def _check_image(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(
            f"expected a uint8 RGB image (H, W, 3), got {image.dtype} of shape {image.shape}"
        )
    return image


def resize_for_caffe(image: np.ndarray, size: int = RESIZE) -> np.ndarray:
    """``image`` (uint8 (H, W, 3)) resized to ``size`` x ``size`` bilinearly; as is if it is."""
    image = _check_image(image)
    if image.shape[:2] == (size, size):
        return image
    import cv2

    return cv2.resize(image, (size, size), interpolation=cv2.INTER_LINEAR)


def _mean_array(mean, size: int) -> np.ndarray:
    """The mean as float32 (3, 1, 1) or (3, size, size)."""
    m = np.asarray(mean, dtype=np.float32)
    if m.shape == (3,):
        return m.reshape(3, 1, 1)
    if m.shape == (1, 3, size, size):
        m = m[0]
    if m.shape == (3, size, size):
        return m
    raise ValueError(
        f"mean must be 3 values (B, G, R) or a (3, {size}, {size}) B, G, R mean image, "
        f"got shape {m.shape}"
    )


def _randint(rng: Rng, high: int) -> int:
    """A uniform integer in [0, high)."""
    if isinstance(rng, np.random.Generator):
        return int(rng.integers(high))
    if rng is None or isinstance(rng, torch.Generator):
        return int(torch.randint(high, (1,), generator=rng).item())
    raise TypeError(
        f"rng must be a numpy.random.Generator or a torch.Generator, got {type(rng).__name__}"
    )


def _preprocess_into(
    out: np.ndarray,
    image: np.ndarray,
    input_size: int,
    mean: np.ndarray,
    resize: int,
    train: bool,
    rng: Rng,
    norm: str = "none",
    photometric: Photometric | None = None,
) -> None:
    img = resize_for_caffe(image, resize)
    if train and photometric is not None and photometric.on:
        img = photometric(img, rng)
    img = normalise_input(img, norm)
    s = input_size
    if s > resize:
        raise ValueError(f"input_size {s} is larger than the resized image ({resize}x{resize})")
    if train:
        y, x = _randint(rng, resize - s + 1), _randint(rng, resize - s + 1)
        mirror = bool(_randint(rng, 2))
    else:
        y = x = (resize - s) // 2
        mirror = False
    crop = img[y : y + s, x : x + s, ::-1]  # RGB -> BGR
    m = mean if mean.shape[1] == 1 else mean[:, y : y + s, x : x + s]
    if mirror:  # mirror image and mean alike == subtract, then mirror (Caffe's order)
        crop, m = crop[:, ::-1], m[:, :, ::-1]
    out[...] = crop.transpose(2, 0, 1)
    out -= m


def preprocess(
    image: np.ndarray,
    input_size: int = 227,
    mean=CAFFE_MEAN_BGR,
    *,
    train: bool = False,
    rng: Rng = None,
    resize: int = RESIZE,
    norm: str = "none",
    photometric: Photometric | None = None,
) -> torch.Tensor:
    """One uint8 RGB (H, W, 3) image -> a Caffe input (3, input_size, input_size) float32.

    ``train=False``: centre crop; ``train=True``: random crop and random mirror drawn from
    ``rng`` (see the module docstring), after the ``photometric`` augmentation if any. ``norm``:
    the front end (:func:`normalise_input`).
    """
    out = np.empty((3, input_size, input_size), np.float32)
    _preprocess_into(
        out, image, input_size, _mean_array(mean, resize), resize, train, rng, norm, photometric
    )
    return torch.from_numpy(out)


def preprocess_batch(
    images: Sequence[np.ndarray],
    network: str | None = None,
    input_size: int = 227,
    mean=None,
    *,
    train: bool = False,
    rng: Rng = None,
    resize: int = RESIZE,
    norm: str = "none",
) -> torch.Tensor:
    """Several images -> one batch (N, 3, input_size, input_size) float32.

    The mean is ``mean`` if given, else the registered mean of ``network``, else
    :data:`CAFFE_MEAN_BGR`; ``norm`` the front end (:func:`normalise_input`).
    """
    if mean is None:
        mean = network_mean(network) if network is not None else CAFFE_MEAN_BGR
    m = _mean_array(mean, resize)
    out = np.empty((len(images), 3, input_size, input_size), np.float32)
    for i, image in enumerate(images):
        _preprocess_into(out[i], image, input_size, m, resize, train, rng, norm)
    return torch.from_numpy(out)


@dataclass(frozen=True)
class CaffeTransform:
    """A picklable per-image transform for a Dataset: ``t(image, rng=None) -> (3, s, s)``."""

    input_size: int = 227
    mean: tuple[float, float, float] = CAFFE_MEAN_BGR
    train: bool = False
    resize: int = RESIZE
    norm: str = "none"
    photometric: Photometric | None = None

    def __call__(self, image: np.ndarray, rng: Rng = None) -> torch.Tensor:
        return preprocess(
            image,
            self.input_size,
            self.mean,
            train=self.train,
            rng=rng,
            resize=self.resize,
            norm=self.norm,
            photometric=self.photometric,
        )


def resize_for(input_size: int) -> int:
    """The resize side that keeps Caffe's crop ratio 227/256 for a crop of ``input_size``."""
    return RESIZE if input_size == 227 else int(round(input_size * RESIZE / 227))


def train_transform(
    network: str,
    input_size: int = 227,
    resize: int | None = None,
    norm: str = "none",
    photometric: Photometric | None = None,
) -> CaffeTransform:
    """Random crop + mirror with the mean of ``network`` (training); resize: :func:`resize_for`;
    ``norm`` the front end, ``photometric`` the augmentation before it."""
    size = resize or resize_for(input_size)
    return CaffeTransform(input_size, tuple(network_mean(network)), True, size, norm, photometric)


def val_transform(
    network: str, input_size: int = 227, resize: int | None = None, norm: str = "none"
) -> CaffeTransform:
    """Centre crop with ``network``'s mean (validation, feature extraction)."""
    size = resize or resize_for(input_size)
    return CaffeTransform(input_size, tuple(network_mean(network)), False, size, norm)
