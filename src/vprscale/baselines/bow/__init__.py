"""SIFT bag-of-words (the paper's classical baseline, FAB-MAP style) with geometric verification.

Each step is a stage with file inputs and outputs (hloc style), configured by a dict merged over
:data:`DEFAULT_BOW_CONF` (:func:`merge_bow_conf`):

1. :func:`extract_sift_stage`: SIFT keypoints and descriptors of every frame of a traverse
   (OpenCV's ``cv2.SIFT_create``; RootSIFT by default) -> one HDF5 file per traverse.
2. :func:`vocabulary_stage`: k-means (faiss) on descriptors sampled from the *reference /
   training* traverses only -> the visual vocabulary (``.npz``).
3. :func:`bow_encode_stage`: hard word assignment, tf-idf, L2 normalisation -> one ``(K,)``
   vector per frame (``.npz``). The idf is fitted on the *reference* traverse (its encode computes
   it; a query's encode reads it from the reference's file via ``idf_from``).
4. :func:`bow_match` / :func:`bow_match_stage`: cosine similarity of the tf-idf vectors
   (method ``bow``) -> a match file of :mod:`vprscale.match.matchfile`.
5. :func:`verify_stage`: re-rank each query's top candidates by the RANSAC inlier count of
   ratio-test SIFT matches (method ``bow_verified``) -> a match file.

Queries never enter a fitted quantity: the vocabulary is fitted on the files the caller passes
(the reference / training traverses), the idf on the reference traverse.

On-disk formats
---------------

Descriptor file (:func:`extract_sift_stage`), ``.h5``, one group per frame named by its frame
index in the traverse (``"0"``, ``"1"``, ...; names never need sanitising), in the order of the
image list::

    /{i}/keypoints     (N, 2) float32  x, y in the *resized* image's pixels (OpenCV convention:
                                       pixel centres at integer coordinates)
    /{i}/descriptors   (N, 128) float16 RootSIFT (unit L2 norm) when ``rootsift``, else
                                       uint8 SIFT (OpenCV's values, which are integers <= 255)
    /{i}/scales        (N,) float32    OpenCV ``KeyPoint.size`` (diameter, resized pixels)
    /{i}/orientations  (N,) float32    OpenCV ``KeyPoint.angle`` (degrees)
    /{i}/responses     (N,) float32    detector response; rows are sorted by it, strongest first
    /{i}.attrs         image (its name), image_size (original w, h), resized_size (w, h),
                       scale (resized / original, <= 1)
    attrs              format, n_images, images (JSON list), descriptor ("rootsift" | "sift"),
                       extractor, conf (JSON of the extraction keys)

A frame without keypoints (a black frame) has ``N = 0``.

Vocabulary (:func:`vocabulary_stage`), ``.npz``: ``centroids`` ``(K, 128)`` float32 and ``meta``
(JSON: descriptor kind, K, seed, niter, descriptors sampled / available, the training files,
``fingerprint`` of the centroids).

BoW vectors (:func:`bow_encode_stage`), ``.npz``: ``vectors`` ``(N, K)`` float32 in frame order
(tf-idf, L2-normalised; all-zero for a frame with no keypoints or only zero-idf words),
``n_keypoints`` ``(N,)`` int32, ``idf`` ``(K,)`` float32 and ``document_frequency`` ``(K,)`` int32
(both fitted on the reference traverse; a query's file carries copies of its reference's), and
``meta`` (JSON: ``role`` reference|query, ``vocabulary_fingerprint``, ``idf_fingerprint``,
``idf_source``, images).

Scores
------

``bow``: cosine of non-negative tf-idf vectors, in [0, 1]. A zero vector (a frame without
keypoints) scores exactly 0 against everything (:func:`vprscale.match.similarity.similarity_matrix`
floors the norms at 1e-12, so ``0 / 1e-12 = 0``, never NaN): the lowest possible score; its best
match is then reference 0 (ties go to the lowest index), with score 0.

``bow_verified``: the match file has the same mode as its ``bow`` input. The first
``verify_top_k`` candidates of each query get ``2 + inliers + 0.25 * cosine`` (in
``[1.75 + inliers, 2.25 + inliers]``: ordered by inlier count, ties by the bow cosine, always
above every unverified reference); the other references keep their bow cosine (<= 1). In
``full`` mode this is the whole ``(Q, R)`` matrix; in ``topk`` mode the input's K columns,
re-sorted. The best-match score that the precision-recall curve thresholds is therefore the best
candidate's inlier count (plus the tie-break).
"""

from __future__ import annotations

import hashlib
import json
import math
import threading
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vprscale.defaults import as_float, as_int, merge_defaults
from vprscale.io import atomic_path, read_image, save_npz
from vprscale.log import logger
from vprscale.match.matchfile import Matches, load_matches, match_descriptors, save_matches
from vprscale.match.similarity import TopK, topk_from_similarity

FORMAT = "vprscale-sift-1"
DESCRIPTOR_DIM = 128

DEFAULT_BOW_CONF: dict[str, Any] = {
    # extraction
    "extractor": "opencv",  # SIFT implementation (EXTRACTORS): opencv or pycolmap
    "rootsift": True,  # Hellinger-normalised SIFT (Arandjelovic & Zisserman 2012)
    "resize_max": 640,  # long side of the grey image in pixels (never upsampled)
    "max_keypoints": 2000,  # keep the strongest (by detector response)
    "contrast_threshold": 0.02,  # OpenCV contrastThreshold (its default 0.04 is too strict here)
    "edge_threshold": 10.0,  # OpenCV edgeThreshold
    # vocabulary
    "vocabulary_size": 1000,  # K visual words (1000-10000 typical)
    "max_descriptors": 200_000,  # k-means training sample cap (sampled from the seed)
    "kmeans_niter": 20,  # k-means iterations
    "seed": 0,  # k-means initialisation and the descriptor sample
    # verification
    "verify_top_k": 20,  # bow candidates re-ranked per query
    "ratio": 0.8,  # Lowe's ratio test on descriptor distances
    "geometry": "fundamental",  # fundamental | homography (GEOMETRIES)
    "ransac_threshold": 3.0,  # max residual in resized pixels (MAGSAC++ sigma bound)
    "ransac_confidence": 0.999,
    "ransac_max_iters": 2000,  # RANSAC iterations at most (wrong pairs run them all)
}

EXTRACT_KEYS = (
    "extractor",
    "rootsift",
    "resize_max",
    "max_keypoints",
    "contrast_threshold",
    "edge_threshold",
)
_VERIFIED_BASE = 2.0  # verified score = base + inliers + tie-break (see the module docstring)
_TIE_WEIGHT = 0.25
_ENCODE_BLOCK = 64  # frames per block of word assignment


# --------------------------------------------------------------------------- configuration


def merge_bow_conf(conf: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """:data:`DEFAULT_BOW_CONF` overlaid with ``conf``, validated.

    Raises:
        ValueError: naming an unknown key, or the key and the expected values of a bad value.
    """
    merged = merge_defaults(DEFAULT_BOW_CONF, conf, "bow")
    for key, registry in (("extractor", EXTRACTORS), ("geometry", GEOMETRIES)):
        if merged[key] not in registry:
            raise ValueError(
                f"bow config {key} must be one of {', '.join(registry)}; got {merged[key]!r}"
            )
    if not isinstance(merged["rootsift"], bool):
        raise ValueError(f"bow config rootsift must be true or false; got {merged['rootsift']!r}")
    for key in ("resize_max", "max_keypoints", "vocabulary_size", "max_descriptors"):
        merged[key] = as_int(merged[key], f"bow config {key}", minimum=1)
    for key in ("kmeans_niter", "verify_top_k", "ransac_max_iters"):
        merged[key] = as_int(merged[key], f"bow config {key}", minimum=1)
    merged["seed"] = as_int(merged["seed"], "bow config seed", minimum=0)
    for key in ("contrast_threshold", "edge_threshold", "ransac_threshold"):
        value = as_float(merged[key], f"bow config {key}")
        if not (value > 0 and math.isfinite(value)):
            raise ValueError(f"bow config {key} must be a positive number; got {merged[key]!r}")
        merged[key] = value
    for key, closed in (("ratio", True), ("ransac_confidence", False)):
        value = as_float(merged[key], f"bow config {key}")
        if not (0 < value < 1 or (closed and value == 1)):
            bound = "(0, 1]" if closed else "(0, 1)"
            raise ValueError(f"bow config {key} must be a number in {bound}; got {merged[key]!r}")
        merged[key] = value
    return merged


def _fingerprint(*arrays: np.ndarray) -> str:
    digest = hashlib.sha1()
    for a in arrays:
        digest.update(np.ascontiguousarray(a).tobytes())
    return digest.hexdigest()[:16]


# --------------------------------------------------------------------------- SIFT extraction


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

    Returns the arrays of one group of the descriptor file (see the module docstring) plus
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


def extract_sift_stage(
    config_bow: Mapping[str, Any] | None,
    image_paths: Sequence[str | Path],
    output_h5: str | Path,
    images: Sequence[str] | None = None,
    threads: int = 1,
) -> list[int]:
    """SIFT features of every frame of one traverse -> one HDF5 file (written atomically).

    Args:
        config_bow: the ``bow`` config (merged over :data:`DEFAULT_BOW_CONF`).
        image_paths: the frames in traverse order; group ``str(i)`` holds frame ``i``.
        output_h5: the descriptor file (layout in the module docstring).
        images: the names stored in the file (e.g. paths relative to the dataset root);
            default: ``str(path)`` of each image path.
        threads: images processed concurrently (OpenCV releases the GIL).

    Returns:
        The number of keypoints of each frame.

    Raises:
        FileNotFoundError / ValueError: naming an image that is missing or cannot be decoded.
    """
    import h5py

    conf = merge_bow_conf(config_bow)
    paths = [Path(p) for p in image_paths]
    names = [str(p) for p in paths] if images is None else [str(n) for n in images]
    if len(names) != len(paths):
        raise ValueError(f"{len(paths)} image paths but {len(names)} image names")
    extract_conf = {k: conf[k] for k in EXTRACT_KEYS}
    logger.info("SIFT of %d frames -> %s; %s", len(paths), output_h5, json.dumps(extract_conf))
    counts: list[int] = []
    t0 = time.perf_counter()
    with (
        atomic_path(output_h5) as tmp,
        h5py.File(tmp, "w") as h5,
        ThreadPoolExecutor(max(1, threads)) as pool,
    ):
        results = pool.map(lambda p: _extract_file(p, conf), paths)
        for i, (name, feats) in enumerate(zip(names, results, strict=True)):
            group = h5.create_group(str(i))
            for key in ("keypoints", "descriptors", "scales", "orientations", "responses"):
                group.create_dataset(key, data=feats[key])
            group.attrs.update(
                {
                    "image": name,
                    "image_size": feats["image_size"],
                    "resized_size": feats["resized_size"],
                    "scale": float(feats["scale"]),
                }
            )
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


def _open_sift(path: str | Path):
    import h5py

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"SIFT descriptor file not found: {path}")
    h5 = h5py.File(path, "r")
    if h5.attrs.get("format") != FORMAT:
        h5.close()
        raise ValueError(f"{path}: not a SIFT descriptor file of extract_sift_stage ({FORMAT})")
    return h5


def load_sift(
    path: str | Path, frames: Sequence[int] | None = None, keypoints: bool = True
) -> SiftFeatures:
    """Read a descriptor file (all frames, or only ``frames``: the others get empty arrays)."""
    with _open_sift(path) as h5:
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


# --------------------------------------------------------------------------- vocabulary


def vocabulary_stage(
    config_bow: Mapping[str, Any] | None,
    descriptor_h5_files: Sequence[str | Path],
    output_npz: str | Path,
    seed: int,
) -> np.ndarray:
    """Fit the visual vocabulary: k-means (faiss) on descriptors of the training traverses.

    Pass only reference / training traverses: the vocabulary is a fitted quantity and must
    never see a query traverse. At most ``max_descriptors`` descriptors are used, drawn without
    replacement from all descriptors of all files with ``numpy.random.default_rng(seed)``; faiss
    k-means runs ``kmeans_niter`` iterations from ``seed``. The same files, config and seed give
    the same vocabulary (on one machine: faiss' BLAS may round differently elsewhere).

    Returns:
        The ``(vocabulary_size, 128)`` float32 centroids (also written to ``output_npz``).

    Raises:
        ValueError: when the files hold fewer descriptors than ``vocabulary_size`` (naming both
            numbers and the files), or mix RootSIFT and SIFT.
    """
    import faiss

    conf = merge_bow_conf(config_bow)
    seed = as_int(seed, "seed", minimum=0)
    files = [Path(f) for f in descriptor_h5_files]
    if not files:
        raise ValueError("vocabulary_stage needs at least one descriptor file")
    k = conf["vocabulary_size"]
    logger.info(
        "vocabulary of %d words from %s (seed %d, max %d descriptors, %d k-means iterations)",
        k,
        ", ".join(map(str, files)),
        seed,
        conf["max_descriptors"],
        conf["kmeans_niter"],
    )
    t0 = time.perf_counter()
    kinds, sizes = set(), []  # sizes: (file index, frame, count)
    for fi, f in enumerate(files):
        with _open_sift(f) as h5:
            kinds.add(str(h5.attrs["descriptor"]))
            for i in range(int(h5.attrs["n_images"])):
                sizes.append((fi, i, h5[str(i)]["descriptors"].shape[0]))
    if len(kinds) > 1:
        raise ValueError(f"descriptor files mix {' and '.join(sorted(kinds))}: {files}")
    total = sum(s[2] for s in sizes)
    if total < k:
        raise ValueError(
            f"too few descriptors for the vocabulary: {total} descriptors in "
            f"{', '.join(map(str, files))}, but vocabulary_size is {k} (need at least {k})"
        )
    n_sample = min(total, conf["max_descriptors"])
    if n_sample < k:
        raise ValueError(
            f"max_descriptors {n_sample} is smaller than vocabulary_size {k} "
            f"({total} descriptors available in {', '.join(map(str, files))})"
        )
    rng = np.random.default_rng(seed)
    chosen = np.sort(rng.choice(total, size=n_sample, replace=False))
    sample = np.empty((n_sample, DESCRIPTOR_DIM), np.float32)
    offsets = np.cumsum([0] + [s[2] for s in sizes])
    filled = 0
    for fi, f in enumerate(files):
        with _open_sift(f) as h5:
            for j, (sfi, i, count) in enumerate(sizes):
                if sfi != fi or count == 0:
                    continue
                lo, hi = np.searchsorted(chosen, [offsets[j], offsets[j + 1]])
                if hi > lo:
                    rows = chosen[lo:hi] - offsets[j]
                    desc = np.asarray(h5[str(i)]["descriptors"], dtype=np.float32)
                    sample[filled : filled + hi - lo] = desc[rows]
                    filled += hi - lo
    assert filled == n_sample
    kmeans = faiss.Kmeans(DESCRIPTOR_DIM, k, niter=conf["kmeans_niter"], seed=seed, verbose=False)
    kmeans.train(sample)
    centroids = np.ascontiguousarray(kmeans.centroids, dtype=np.float32)
    meta = {
        "descriptor": kinds.pop(),
        "vocabulary_size": k,
        "seed": seed,
        "kmeans_niter": conf["kmeans_niter"],
        "n_descriptors": int(n_sample),
        "n_available": int(total),
        "files": [str(f) for f in files],
        "fingerprint": _fingerprint(centroids),
    }
    save_npz(output_npz, centroids=centroids, meta=np.array(json.dumps(meta)))
    logger.info(
        "vocabulary of %d words from %d of %d descriptors in %.1f s -> %s",
        k,
        n_sample,
        total,
        time.perf_counter() - t0,
        output_npz,
    )
    return centroids


def load_vocabulary(path: str | Path) -> tuple[np.ndarray, dict]:
    """``(centroids (K, 128) float32, meta)`` of a vocabulary file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"vocabulary file not found: {path}")
    with np.load(path) as data:
        if "centroids" not in data.files:
            raise ValueError(f"{path}: not a vocabulary file (no 'centroids')")
        return np.asarray(data["centroids"], np.float32), json.loads(str(data["meta"]))


# --------------------------------------------------------------------------- encoding


def assign_words(descriptors: np.ndarray, centroids: np.ndarray, index=None) -> np.ndarray:
    """Hard assignment: the nearest centroid (L2) of each descriptor, ``(N,)`` int64.

    ``index`` may be a prepared ``faiss.IndexFlatL2`` holding ``centroids``.
    """
    import faiss

    d = np.ascontiguousarray(descriptors, dtype=np.float32).reshape(-1, DESCRIPTOR_DIM)
    if d.shape[0] == 0:
        return np.zeros(0, np.int64)
    if index is None:
        index = faiss.IndexFlatL2(DESCRIPTOR_DIM)
        index.add(np.ascontiguousarray(centroids, dtype=np.float32))
    _, words = index.search(d, 1)
    return words[:, 0].astype(np.int64)


def term_counts(words: Sequence[np.ndarray], vocabulary_size: int) -> np.ndarray:
    """``(N, K)`` int32 word counts of N frames, from each frame's assigned words."""
    counts = np.zeros((len(words), vocabulary_size), np.int32)
    for i, w in enumerate(words):
        if len(w):
            counts[i] = np.bincount(w, minlength=vocabulary_size)
    return counts


def compute_idf(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse document frequency of each word over the (reference) frames of ``counts``.

    ``idf_w = log(N / n_w)`` with ``N`` the number of frames (all of them, with or without
    keypoints) and ``n_w`` the number of frames containing word ``w``; a word that no frame
    contains gets ``idf = 0`` (it cannot tell references apart). Returns ``(idf (K,) float32,
    n_w (K,) int32)``.
    """
    counts = np.asarray(counts)
    n = counts.shape[0]
    df = np.count_nonzero(counts, axis=0).astype(np.int32)
    idf = np.zeros(counts.shape[1], np.float64)
    seen = df > 0
    idf[seen] = np.log(n / df[seen])
    return idf.astype(np.float32), df


def tfidf(counts: np.ndarray, idf: np.ndarray) -> np.ndarray:
    """tf-idf vectors, L2-normalised: ``v_w = (c_w / n) * idf_w`` then ``v / ||v||``.

    ``counts`` ``(N, K)``, ``idf`` ``(K,)``; ``n`` (the frame's number of words) cancels in the
    normalisation. A row whose vector is zero (no keypoints, or only zero-idf words) stays zero.
    Returns ``(N, K)`` float32.
    """
    v = np.asarray(counts, np.float32) * np.asarray(idf, np.float32)[None, :]
    norms = np.linalg.norm(v, axis=1, keepdims=True)
    np.divide(v, norms, out=v, where=norms > 0)
    return v


@dataclass
class BowVectors:
    """A BoW vector file in memory (see the module docstring)."""

    vectors: np.ndarray  # (N, K) float32
    n_keypoints: np.ndarray  # (N,) int32
    idf: np.ndarray  # (K,) float32
    document_frequency: np.ndarray  # (K,) int32
    meta: dict


def load_bow(path: str | Path) -> BowVectors:
    """Read a BoW vector file written by :func:`bow_encode_stage`."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"BoW vector file not found: {path}")
    with np.load(path) as data:
        missing = {"vectors", "idf", "meta"} - set(data.files)
        if missing:
            raise ValueError(f"{path}: not a BoW vector file (no {', '.join(sorted(missing))})")
        return BowVectors(
            vectors=data["vectors"],
            n_keypoints=data["n_keypoints"],
            idf=data["idf"],
            document_frequency=data["document_frequency"],
            meta=json.loads(str(data["meta"])),
        )


def bow_encode_stage(
    config_bow: Mapping[str, Any] | None,
    descriptor_h5: str | Path,
    vocabulary_npz: str | Path,
    output_npz: str | Path,
    idf_from: str | Path | None = None,
) -> np.ndarray:
    """tf-idf BoW vectors of every frame of one traverse -> ``output_npz``.

    Args:
        descriptor_h5: the traverse's descriptor file (:func:`extract_sift_stage`).
        vocabulary_npz: the vocabulary (:func:`vocabulary_stage`).
        idf_from: ``None`` for the *reference* traverse: its own frames fit the idf
            (:func:`compute_idf`), stored in the output. For a *query* traverse: the
            reference's BoW file, whose idf is used (so the query never fits anything); it must
            come from the same vocabulary.

    Returns:
        ``(N, K)`` float32 vectors in frame order (all-zero for a frame without keypoints).
    """
    import faiss

    merge_bow_conf(config_bow)  # validated; encoding has no knobs of its own
    centroids, vmeta = load_vocabulary(vocabulary_npz)
    k = centroids.shape[0]
    logger.info(
        "BoW encoding of %s with %s (%d words, %s), idf from %s",
        descriptor_h5,
        vocabulary_npz,
        k,
        vmeta["descriptor"],
        idf_from or "this traverse (reference)",
    )
    t0 = time.perf_counter()
    index = faiss.IndexFlatL2(DESCRIPTOR_DIM)
    index.add(centroids)
    with _open_sift(descriptor_h5) as h5:
        kind = str(h5.attrs["descriptor"])
        if kind != vmeta["descriptor"]:
            raise ValueError(
                f"{descriptor_h5} holds {kind} descriptors but the vocabulary {vocabulary_npz} "
                f"was fitted on {vmeta['descriptor']}"
            )
        images = json.loads(h5.attrs["images"])
        extract_conf = json.loads(h5.attrs["conf"])
        n = int(h5.attrs["n_images"])
        counts = np.zeros((n, k), np.int32)
        n_kp = np.zeros(n, np.int32)
        for start in range(0, n, _ENCODE_BLOCK):
            block = [
                np.asarray(h5[str(i)]["descriptors"], np.float32)
                for i in range(start, min(n, start + _ENCODE_BLOCK))
            ]
            sizes = np.array([len(b) for b in block])
            n_kp[start : start + len(block)] = sizes
            words = assign_words(np.concatenate(block), centroids, index)
            owner = np.repeat(np.arange(len(block)), sizes)
            counts[start : start + len(block)] = np.bincount(
                owner * k + words, minlength=len(block) * k
            ).reshape(len(block), k)
    if idf_from is None:
        idf, df = compute_idf(counts)
        role, source = "reference", "self"
    else:
        ref = load_bow(idf_from)
        if ref.meta.get("vocabulary_fingerprint") != vmeta["fingerprint"]:
            raise ValueError(
                f"idf file {idf_from} was encoded with another vocabulary than {vocabulary_npz}"
            )
        if ref.meta.get("role") != "reference":
            raise ValueError(f"idf file {idf_from} is not a reference traverse's BoW file")
        idf, df = ref.idf, ref.document_frequency
        role, source = "query", str(idf_from)
    vectors = tfidf(counts, idf)
    meta = {
        "method": "bow",
        "role": role,
        "descriptor": kind,
        "vocabulary_size": k,
        "vocabulary_fingerprint": vmeta["fingerprint"],
        "idf_fingerprint": _fingerprint(idf),
        "idf_source": source,
        "descriptor_file": str(descriptor_h5),
        "n_images": n,
        "images": images,
        "extraction": extract_conf,  # as the descriptor file records it
    }
    save_npz(
        output_npz,
        vectors=vectors,
        n_keypoints=n_kp,
        idf=idf,
        document_frequency=df,
        meta=np.array(json.dumps(meta)),
    )
    zero = int(np.count_nonzero(~vectors.any(axis=1)))
    logger.info(
        "%d frames encoded in %.2f s (%d with a zero vector) -> %s",
        n,
        time.perf_counter() - t0,
        zero,
        output_npz,
    )
    return vectors


# --------------------------------------------------------------------------- matching


def bow_match(
    query_vectors: np.ndarray,
    reference_vectors: np.ndarray,
    matching_conf: Mapping[str, Any],
    meta: Mapping[str, Any] | None = None,
) -> Matches:
    """Cosine matches of tf-idf vectors (method ``bow``) as the ``matching`` config says.

    ``matching_conf`` is the config's ``matching`` section (``mode``, ``k``, ``chunk_size``).
    Zero vectors score 0 against everything (the lowest score; never NaN).
    """
    return match_descriptors(
        query_vectors,
        reference_vectors,
        "cosine",
        dict(matching_conf),
        {"method": "bow", **(meta or {})},
    )


def bow_match_stage(
    matching_conf: Mapping[str, Any],
    query_bow: str | Path,
    reference_bow: str | Path,
    output: str | Path,
) -> Matches:
    """:func:`bow_match` of two BoW vector files -> a match file (:func:`save_matches`).

    Raises ``ValueError`` unless the query was encoded with the reference's vocabulary and idf.
    """
    query, reference = load_bow(query_bow), load_bow(reference_bow)
    for key in ("vocabulary_fingerprint", "idf_fingerprint"):
        if query.meta.get(key) != reference.meta.get(key):
            raise ValueError(
                f"query {query_bow} and reference {reference_bow} differ in {key} "
                "(encode the query with idf_from=<the reference's BoW file>)"
            )
    t0 = time.perf_counter()
    meta = {
        "vocabulary_size": reference.meta["vocabulary_size"],
        "descriptor": reference.meta["descriptor"],
        "vocabulary_fingerprint": reference.meta["vocabulary_fingerprint"],
    }
    matches = bow_match(query.vectors, reference.vectors, matching_conf, meta)
    logger.info(
        "bow: %s x %s in %.2f s -> %s",
        query.vectors.shape,
        reference.vectors.shape,
        time.perf_counter() - t0,
        output,
    )
    save_matches(output, matches)
    return matches


# --------------------------------------------------------------------------- verification


def ratio_matches(query: np.ndarray, reference: np.ndarray, ratio: float) -> np.ndarray:
    """Lowe's ratio test: ``(M, 2)`` int64 pairs ``(i, j)`` where reference descriptor ``j`` is
    query descriptor ``i``'s nearest neighbour (L2) and ``d1 < ratio * d2``.

    Fewer than two reference descriptors (no second neighbour) -> no matches.
    """
    q = np.asarray(query, np.float32)
    r = np.asarray(reference, np.float32)
    if len(q) == 0 or len(r) < 2:
        return np.zeros((0, 2), np.int64)
    # squared distances up to the per-row constant |q|^2, added back for the two best only
    d2 = np.einsum("ij,ij->i", r, r)[None, :] - 2.0 * (q @ r.T)
    rows = np.arange(len(q))
    best = np.argmin(d2, axis=1)
    first = d2[rows, best].copy()
    d2[rows, best] = np.inf
    second = d2.min(axis=1)
    qn = np.einsum("ij,ij->i", q, q)
    first = np.maximum(first + qn, 0.0)
    second = np.maximum(second + qn, 0.0)
    keep = first < (ratio * ratio) * second
    return np.stack([rows[keep], best[keep]], axis=1).astype(np.int64)


def _inliers_fundamental(p1: np.ndarray, p2: np.ndarray, conf: Mapping[str, Any]):
    import cv2

    return cv2.findFundamentalMat(
        p1,
        p2,
        cv2.USAC_MAGSAC,
        conf["ransac_threshold"],
        conf["ransac_confidence"],
        conf["ransac_max_iters"],
    )


def _inliers_homography(p1: np.ndarray, p2: np.ndarray, conf: Mapping[str, Any]):
    import cv2

    return cv2.findHomography(
        p1,
        p2,
        cv2.USAC_MAGSAC,
        conf["ransac_threshold"],
        maxIters=conf["ransac_max_iters"],
        confidence=conf["ransac_confidence"],
    )


# name -> (minimal number of matches, estimator returning (model, inlier mask))
GEOMETRIES: dict[str, tuple[int, Callable]] = {
    "fundamental": (8, _inliers_fundamental),
    "homography": (4, _inliers_homography),
}


def count_inliers(
    query_keypoints: np.ndarray,
    reference_keypoints: np.ndarray,
    matches: np.ndarray,
    conf: Mapping[str, Any],
) -> int:
    """RANSAC (OpenCV USAC MAGSAC++) inliers of the putative ``matches`` under ``geometry``.

    Fewer matches than the model's minimum (8 for a fundamental matrix, 4 for a homography), a
    degenerate configuration, or no model found -> 0, never an exception.
    """
    import cv2

    minimum, estimate = GEOMETRIES[conf["geometry"]]
    if len(matches) < minimum:
        return 0
    p1 = np.ascontiguousarray(query_keypoints[matches[:, 0]], np.float32)
    p2 = np.ascontiguousarray(reference_keypoints[matches[:, 1]], np.float32)
    try:
        model, mask = estimate(p1, p2, conf)
    except cv2.error as err:  # degenerate input (e.g. all points identical)
        logger.debug("RANSAC failed on %d matches: %s", len(matches), err)
        return 0
    if model is None or mask is None or model.size == 0:
        return 0
    return int(np.count_nonzero(mask))


def verify_pair(
    query_keypoints: np.ndarray,
    query_descriptors: np.ndarray,
    reference_keypoints: np.ndarray,
    reference_descriptors: np.ndarray,
    conf: Mapping[str, Any],
) -> int:
    """Inlier count of one (query, reference) pair: ratio test, then RANSAC."""
    m = ratio_matches(query_descriptors, reference_descriptors, conf["ratio"])
    return count_inliers(query_keypoints, reference_keypoints, m, conf)


def verified_score(inliers: np.ndarray, similarity: np.ndarray) -> np.ndarray:
    """``2 + inliers + 0.25 * clip(cosine, -1, 1)``: above every unverified cosine (<= 1),
    ordered by inlier count, ties broken by the bow cosine."""
    s = np.clip(np.asarray(similarity, np.float64), -1.0, 1.0)
    return (_VERIFIED_BASE + np.asarray(inliers, np.float64) + _TIE_WEIGHT * s).astype(np.float32)


def verify_stage(
    config_bow: Mapping[str, Any] | None,
    bow_matches_npz: str | Path,
    query_h5: str | Path,
    reference_h5: str | Path,
    output_npz: str | Path,
    threads: int = 1,
) -> Matches:
    """Geometric verification of the bow candidates (method ``bow_verified``) -> a match file.

    Each query's first ``verify_top_k`` bow candidates are re-scored with
    :func:`verified_score` of their inlier count (:func:`verify_pair`); everything else keeps
    its bow cosine. The output has the input's mode (full matrix or top-K; see the module
    docstring). Queries are verified ``threads`` at a time (numpy and OpenCV release the GIL).
    Memory: the descriptors of all queries and of the candidate references, as float32.

    Raises:
        ValueError: when the match file is not a cosine (bow) match file, or its shape does not
            match the descriptor files' numbers of frames.
    """
    from threadpoolctl import threadpool_limits

    conf = merge_bow_conf(config_bow)
    bow = load_matches(bow_matches_npz)
    if bow.meta.get("metric") != "cosine":
        raise ValueError(
            f"{bow_matches_npz}: verification needs cosine (bow) matches, got metric "
            f"{bow.meta.get('metric')!r}"
        )
    top_k = conf["verify_top_k"]
    if bow.similarity is not None:
        n_q, n_r = bow.similarity.shape
        cand = topk_from_similarity(bow.similarity, top_k)
        cand_idx, cand_sim = cand.indices, cand.scores
    else:
        n_q = bow.topk.indices.shape[0]
        n_r = None
        cand_idx = bow.topk.indices[:, :top_k]
        cand_sim = bow.topk.scores[:, :top_k]
    with _open_sift(query_h5) as h5:
        nq_file = int(h5.attrs["n_images"])
    with _open_sift(reference_h5) as h5:
        nr_file = int(h5.attrs["n_images"])
    if nq_file != n_q or (n_r is not None and nr_file != n_r):
        raise ValueError(
            f"{bow_matches_npz} has {n_q} queries x {n_r if n_r is not None else '?'} references "
            f"but {query_h5} has {nq_file} frames and {reference_h5} {nr_file}"
        )
    if cand_idx.size and cand_idx.max() >= nr_file:
        raise ValueError(
            f"{bow_matches_npz} names reference {cand_idx.max()} but {reference_h5} has "
            f"{nr_file} frames"
        )
    logger.info(
        "verifying the top %d bow candidates of %d queries (%s, ratio %.2f, threshold %.1f px, "
        "%d threads)",
        cand_idx.shape[1],
        n_q,
        conf["geometry"],
        conf["ratio"],
        conf["ransac_threshold"],
        threads,
    )
    t0 = time.perf_counter()
    query = load_sift(query_h5)
    reference = load_sift(reference_h5, frames=np.unique(cand_idx[cand_idx >= 0]))
    if query.descriptor != reference.descriptor:
        raise ValueError(
            f"{query_h5} holds {query.descriptor} but {reference_h5} {reference.descriptor}"
        )
    t_load = time.perf_counter() - t0

    def verify_query(qi: int) -> np.ndarray:
        out = np.zeros(cand_idx.shape[1], np.int64)
        for j, ri in enumerate(cand_idx[qi]):
            if ri >= 0:
                out[j] = verify_pair(
                    query.keypoints[qi],
                    query.descriptors[qi],
                    reference.keypoints[ri],
                    reference.descriptors[ri],
                    conf,
                )
        return out

    # one BLAS thread per worker: the (N_q, N_r) products are small, and OpenBLAS threads
    # spinning beside the pool's threads made the ratio test about twice as slow
    with threadpool_limits(1, user_api="blas"), ThreadPoolExecutor(max(1, threads)) as pool:
        inliers = (
            np.stack(list(pool.map(verify_query, range(n_q))))
            if n_q
            else np.zeros(cand_idx.shape, np.int64)
        )
    n_pairs = int(np.count_nonzero(cand_idx >= 0))
    elapsed = time.perf_counter() - t0 - t_load
    scores = verified_score(inliers, cand_sim)
    meta = {
        **{k: v for k, v in bow.meta.items() if k not in ("method",)},
        "method": "bow_verified",
        "bow_matches": str(bow_matches_npz),
        "verify_top_k": int(cand_idx.shape[1]),
        "ratio": conf["ratio"],
        "geometry": conf["geometry"],
        "ransac_threshold": conf["ransac_threshold"],
        "score": "2 + inliers + 0.25 * cosine for verified candidates, cosine otherwise",
    }
    if bow.similarity is not None:
        sim = np.array(bow.similarity, dtype=np.float32, copy=True)
        rows = np.repeat(np.arange(n_q), cand_idx.shape[1])
        sim[rows, cand_idx.reshape(-1)] = scores.reshape(-1)
        matches = Matches(similarity=sim, meta=meta)
    else:
        idx = bow.topk.indices.copy()
        sc = bow.topk.scores.astype(np.float32, copy=True)
        valid = idx[:, : cand_idx.shape[1]] >= 0
        sc[:, : cand_idx.shape[1]] = np.where(valid, scores, sc[:, : cand_idx.shape[1]])
        order = np.lexsort((idx, -sc, idx < 0), axis=1)
        matches = Matches(
            topk=TopK(
                indices=np.take_along_axis(idx, order, axis=1),
                scores=np.take_along_axis(sc, order, axis=1),
            ),
            meta=meta,
        )
    save_matches(output_npz, matches)
    logger.info(
        "%d pairs verified in %.1f s (%.1f pairs/s; descriptors loaded in %.1f s), median "
        "inliers of the best candidate %.0f -> %s",
        n_pairs,
        elapsed,
        n_pairs / max(elapsed, 1e-9),
        t_load,
        float(np.median(inliers.max(axis=1))) if inliers.size else 0.0,
        output_npz,
    )
    return matches


# --------------------------------------------------------------------------- workflow stages


def sift_traverse_stage(
    config: dict, index_file: str | Path, output: str | Path, threads: int = 1
) -> list[int]:
    """:func:`extract_sift_stage` over the frames of one traverse index (checked unchanged)."""
    from vprscale.datasets.index import load_index

    index = load_index(index_file)
    paths = index.verify()
    return extract_sift_stage(
        merge_bow_conf(config.get("bow")), paths, output, images=index.images, threads=threads
    )


def vocabulary_traverse_stage(config: dict, reference_h5: str | Path, output: str | Path):
    """:func:`vocabulary_stage` on the reference traverse's descriptors only (never a query)."""
    conf = merge_bow_conf(config.get("bow"))
    return vocabulary_stage(conf, [reference_h5], output, seed=conf["seed"])
