"""Step 1 of the bag-of-words: SIFT features of every frame of a traverse -> one HDF5 file.

Rule ``sift_features`` (:func:`sift_features`). The file layout is in the package docstring
(:mod:`vprscale.baselines.bow`); :func:`write_sift` writes it, :func:`load_sift` reads it.
"""

from __future__ import annotations

import json
import threading
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vprscale.io import atomic_path, open_h5, read_image
from vprscale.log import job_threads, logger

FORMAT = "vprscale-sift-1"
DESCRIPTOR_DIM = 128

# the merged bow conf's keys that extraction reads (and records in the file's ``conf`` attribute)
CONF_KEYS = (
    "extractor",
    "rootsift",
    "resize_max",
    "max_keypoints",
    "contrast_threshold",
    "edge_threshold",
)
_FRAME_ARRAYS = ("keypoints", "descriptors", "scales", "orientations", "responses")


# --------------------------------------------------------------------------- one image


def rootsift(descriptors: np.ndarray) -> np.ndarray:
    """RootSIFT: L1-normalise each SIFT descriptor, then take the element-wise square root.

    The result has unit L2 norm (a zero descriptor stays zero), so Euclidean distance between
    RootSIFT vectors is the Hellinger distance between the original histograms. ``(N, 128)``
    float32 in, float32 out.
    """
    d = np.asarray(descriptors, dtype=np.float32)
    l1 = np.maximum(np.abs(d).sum(axis=1, keepdims=True), 1e-12)
    return np.sqrt(np.abs(d) / l1)


def resize_grey(grey: np.ndarray, resize_max: int) -> tuple[np.ndarray, float]:
    """Resize so that the long side is ``resize_max`` pixels (area interpolation; never
    upsample). Returns the image and the scale ``resized / original`` (1.0 when unchanged)."""
    import cv2

    h, w = grey.shape[:2]
    scale = min(1.0, resize_max / max(h, w))
    if scale >= 1.0:
        return grey, 1.0
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    return cv2.resize(grey, size, interpolation=cv2.INTER_AREA), scale


def _sift_opencv(grey: np.ndarray, conf: Mapping[str, Any]) -> dict[str, np.ndarray]:
    import cv2

    sift = cv2.SIFT_create(
        nfeatures=conf["max_keypoints"],
        contrastThreshold=conf["contrast_threshold"],
        edgeThreshold=conf["edge_threshold"],
    )
    kps, desc = sift.detectAndCompute(grey, None)
    if not kps:
        desc = np.zeros((0, DESCRIPTOR_DIM), np.float32)
    return {
        "keypoints": np.array([k.pt for k in kps], np.float32).reshape(-1, 2),
        "descriptors": np.asarray(desc, np.float32).reshape(-1, DESCRIPTOR_DIM),
        "scales": np.array([k.size for k in kps], np.float32),
        "orientations": np.array([k.angle for k in kps], np.float32),
        "responses": np.array([k.response for k in kps], np.float32),
    }


_PYCOLMAP = threading.local()  # one pycolmap.Sift per thread and setting


def _sift_pycolmap(grey: np.ndarray, conf: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """COLMAP's SIFT (pycolmap, CPU) with the same settings as OpenCV's where they correspond.

    ``contrast_threshold`` is OpenCV's (divided by the 3 scales per octave, as both libraries
    do internally: COLMAP's ``peak_threshold``); descriptors are requested L2-normalised, i.e.
    plain SIFT, so that RootSIFT (or uint8 SIFT, x 512 as COLMAP stores them) is made here as for
    OpenCV. Keypoints move from COLMAP's pixel convention (pixel centres at +0.5) to OpenCV's.
    COLMAP gives no detector response, so ``responses`` is the keypoint scale (larger first when
    ``max_keypoints`` cuts), and ``scales`` is COLMAP's scale, not OpenCV's diameter.
    """
    import pycolmap

    key = (conf["max_keypoints"], conf["contrast_threshold"], conf["edge_threshold"])
    cache = getattr(_PYCOLMAP, "extractors", None)
    if cache is None:
        cache = _PYCOLMAP.extractors = {}
    if key not in cache:
        options = pycolmap.FeatureExtractionOptions()
        options.num_threads = 1
        options.sift.max_num_features = int(conf["max_keypoints"])
        options.sift.peak_threshold = float(conf["contrast_threshold"]) / 3.0
        options.sift.edge_threshold = float(conf["edge_threshold"])
        options.sift.normalization = pycolmap.Normalization.L2
        with warnings.catch_warnings():  # pycolmap 4 deprecates Sift for FeatureExtractor,
            warnings.simplefilter("ignore", DeprecationWarning)  # whose results are C++ objects
            cache[key] = pycolmap.Sift(options, pycolmap.Device.cpu)
    keypoints, desc = cache[key].extract(np.ascontiguousarray(grey, dtype=np.uint8))
    keypoints = np.asarray(keypoints, np.float32).reshape(-1, 4)
    desc = np.asarray(desc, np.float32).reshape(-1, DESCRIPTOR_DIM)
    if not conf["rootsift"]:
        desc = desc * 512.0  # COLMAP's unsigned-byte scale: comparable to OpenCV's values
    return {
        "keypoints": keypoints[:, :2] - 0.5,
        "descriptors": desc,
        "scales": keypoints[:, 2].copy(),
        "orientations": np.degrees(keypoints[:, 3]).astype(np.float32),
        "responses": keypoints[:, 2].copy(),
    }


# name -> function(grey uint8 image, conf) -> dict of keypoints, descriptors (float32 SIFT),
# scales, orientations, responses.
EXTRACTORS: dict[str, Callable[[np.ndarray, Mapping[str, Any]], dict[str, np.ndarray]]] = {
    "opencv": _sift_opencv,
    "pycolmap": _sift_pycolmap,
}


def extract_sift(grey: np.ndarray, conf: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """SIFT features of one grey uint8 image as configured (``conf`` already merged).

    Returns the arrays of one group of the descriptor file (see the package docstring) plus
    ``resized_size`` and ``scale``: the image is resized first (:func:`resize_grey`), at most
    ``max_keypoints`` are kept (strongest response first, stable), descriptors are RootSIFT
    float16 or SIFT uint8.
    """
    small, scale = resize_grey(grey, conf["resize_max"])
    feats = EXTRACTORS[conf["extractor"]](small, conf)
    order = np.argsort(-feats["responses"], kind="stable")[: conf["max_keypoints"]]
    feats = {k: v[order] for k, v in feats.items()}
    if conf["rootsift"]:
        feats["descriptors"] = rootsift(feats["descriptors"]).astype(np.float16)
    else:
        feats["descriptors"] = np.clip(np.rint(feats["descriptors"]), 0, 255).astype(np.uint8)
    feats["resized_size"] = np.array([small.shape[1], small.shape[0]], np.int32)
    feats["scale"] = np.float64(scale)
    return feats


def _extract_file(path: str | Path, conf: Mapping[str, Any]) -> dict[str, np.ndarray]:
    grey = read_image(path, grayscale=True)  # raises naming the file
    feats = extract_sift(grey, conf)
    feats["image_size"] = np.array([grey.shape[1], grey.shape[0]], np.int32)
    return feats


# --------------------------------------------------------------------------- the file


def _write_frame(h5, i: int, name: str, feats: Mapping[str, np.ndarray]) -> None:
    group = h5.create_group(str(i))
    for key in _FRAME_ARRAYS:
        group.create_dataset(key, data=feats[key])
    group.attrs.update(
        {
            "image": name,
            "image_size": feats["image_size"],
            "resized_size": feats["resized_size"],
            "scale": float(feats["scale"]),
        }
    )


def write_sift(
    image_paths: Sequence[str | Path],
    output_h5: str | Path,
    conf: Mapping[str, Any],
    images: Sequence[str] | None = None,
    threads: int = 1,
) -> list[int]:
    """SIFT features (:func:`extract_sift`) of every image -> one HDF5 file (written atomically).

    Args:
        image_paths: the frames in traverse order; group ``str(i)`` holds frame ``i``.
        output_h5: the descriptor file (layout in the package docstring).
        conf: the merged bow conf, or at least its :data:`CONF_KEYS` (recorded in the file).
        images: the names stored in the file (e.g. paths relative to the dataset root);
            default: ``str(path)`` of each image path.
        threads: images processed concurrently (OpenCV releases the GIL).

    Returns:
        The number of keypoints of each frame.

    Raises:
        FileNotFoundError / ValueError: naming an image that is missing or cannot be decoded.
    """
    import h5py

    paths = [Path(p) for p in image_paths]
    names = [str(p) for p in paths] if images is None else [str(n) for n in images]
    if len(names) != len(paths):
        raise ValueError(f"{len(paths)} image paths but {len(names)} image names")
    extract_conf = {k: conf[k] for k in CONF_KEYS}
    logger.info("SIFT of %d frames -> %s; %s", len(paths), output_h5, json.dumps(extract_conf))
    counts: list[int] = []
    t0 = time.perf_counter()
    with (
        atomic_path(output_h5) as tmp,
        h5py.File(tmp, "w") as h5,
        job_threads(threads) as pool,
    ):
        results = pool.map(lambda p: _extract_file(p, extract_conf), paths)
        for i, (name, feats) in enumerate(zip(names, results, strict=True)):
            _write_frame(h5, i, name, feats)
            counts.append(len(feats["keypoints"]))
            if (i + 1) % 500 == 0:
                logger.info("  %d / %d frames", i + 1, len(paths))
        h5.attrs.update(
            {
                "format": FORMAT,
                "n_images": len(paths),
                "images": json.dumps(names),
                "descriptor": "rootsift" if conf["rootsift"] else "sift",
                "extractor": conf["extractor"],
                "conf": json.dumps(extract_conf),
            }
        )
    elapsed = time.perf_counter() - t0
    empty = sum(c == 0 for c in counts)
    logger.info(
        "%d frames in %.1f s (%.1f images/s), %.0f keypoints per frame on average, %d without "
        "keypoints",
        len(paths),
        elapsed,
        len(paths) / max(elapsed, 1e-9),
        float(np.mean(counts)) if counts else 0.0,
        empty,
    )
    return counts


@dataclass
class SiftFeatures:
    """A descriptor file in memory: per frame, float32 keypoints ``(N_i, 2)`` and descriptors
    ``(N_i, 128)`` (RootSIFT or SIFT as ``descriptor`` says), in frame order."""

    path: Path
    images: list[str]
    descriptor: str
    keypoints: list[np.ndarray]
    descriptors: list[np.ndarray]

    def __len__(self) -> int:
        return len(self.images)


def open_sift(path: str | Path):
    """The descriptor file opened read-only (``h5py.File``; close it, e.g. with ``with``).

    Raises ``FileNotFoundError`` / ``ValueError`` naming a missing file or one of another format.
    """

    path = Path(path)
    h5 = open_h5(path, "SIFT descriptor file")
    if h5.attrs.get("format") != FORMAT:
        h5.close()
        raise ValueError(f"{path}: not a SIFT descriptor file of sift_features ({FORMAT})")
    return h5


def load_sift(
    path: str | Path, frames: Sequence[int] | None = None, keypoints: bool = True
) -> SiftFeatures:
    """Read a descriptor file (all frames, or only ``frames``: the others get empty arrays)."""
    with open_sift(path) as h5:
        n = int(h5.attrs["n_images"])
        wanted = range(n) if frames is None else sorted(set(int(f) for f in frames))
        empty_k = np.zeros((0, 2), np.float32)
        empty_d = np.zeros((0, DESCRIPTOR_DIM), np.float32)
        kps, descs = [empty_k] * n, [empty_d] * n
        for i in wanted:
            group = h5[str(i)]
            descs[i] = np.asarray(group["descriptors"], dtype=np.float32)
            if keypoints:
                kps[i] = np.asarray(group["keypoints"], dtype=np.float32)
        return SiftFeatures(
            path=Path(path),
            images=json.loads(h5.attrs["images"]),
            descriptor=str(h5.attrs["descriptor"]),
            keypoints=kps,
            descriptors=descs,
        )


# --------------------------------------------------------------------------- the stage


def sift_features(
    conf: Mapping[str, Any], inputs: Mapping[str, str], output: str, threads: int = 1
) -> list[int]:
    """Rule ``sift_features``: :func:`write_sift` of the frames of one traverse index.

    ``conf``: :data:`CONF_KEYS` of the merged bow conf (``extractor``, ``rootsift``,
    ``resize_max``, ``max_keypoints``, ``contrast_threshold``, ``edge_threshold``).
    ``inputs``: ``index``, the traverse index (JSON; its frames are checked unchanged, and its
    image names are stored in the file). ``output``: the descriptor file (``sift.h5``).
    ``threads``: images extracted concurrently. Returns the keypoints of each frame.
    """
    from vprscale.datasets.index import load_index

    index = load_index(inputs["index"])
    paths = index.verify()
    return write_sift(paths, output, conf, images=index.images, threads=threads)
