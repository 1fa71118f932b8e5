"""SIFT bag-of-words (the paper's classical baseline, FAB-MAP style) with geometric verification.

One module per step, each with the stage function of its rule (``stage(conf, inputs, output)``;
hloc style: files in, files out). Every stage's ``conf`` is the merged ``bow`` config
(:func:`merge_bow_conf`, over :data:`DEFAULT_BOW_CONF`) cut to the ``CONF_KEYS`` of its module;
the stages never merge defaults again.

1. :func:`.sift.sift_features`: SIFT keypoints and descriptors of every frame of a traverse
   (OpenCV's ``cv2.SIFT_create``; RootSIFT by default) -> one HDF5 file per traverse.
2. :func:`.vocabulary.bow_vocabulary`: k-means (faiss) on descriptors sampled from the
   *reference / training* traverses only -> the visual vocabulary (``.npz``).
3. :func:`.tfidf.bow_encode`: hard word assignment, tf-idf, L2 normalisation -> one ``(K,)``
   vector per frame (``.npz``). The idf is fitted on the *reference* traverse (its encode computes
   it; a query's encode reads it from the reference's file, its ``idf`` input).
4. :func:`.tfidf.match_bow`: cosine similarity of the tf-idf vectors (:func:`.tfidf.bow_match`;
   method ``bow``) -> a match file of :mod:`vprscale.match.matchfile`.
5. :func:`.verify.verify_bow`: re-rank each query's top candidates by the RANSAC inlier count of
   ratio-test SIFT matches (method ``bow_verified``) -> a match file.

Queries never enter a fitted quantity: the vocabulary is fitted on the files the caller passes
(the reference / training traverses), the idf on the reference traverse.

On-disk formats
---------------

Descriptor file (:func:`.sift.sift_features`, :func:`.sift.write_sift`), ``.h5``, one group per
frame named by its frame index in the traverse (``"0"``, ``"1"``, ...; names never need
sanitising), in the order of the image list::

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

Vocabulary (:func:`.vocabulary.bow_vocabulary`), ``.npz``: ``centroids`` ``(K, 128)`` float32
and ``meta`` (JSON: descriptor kind, K, seed, niter, descriptors sampled / available, the
training files, ``fingerprint`` of the centroids).

BoW vectors (:func:`.tfidf.bow_encode`), ``.npz``: ``vectors`` ``(N, K)`` float32 in frame order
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

Importing this package loads no OpenCV, pycolmap, faiss or h5py; the step modules load them
when a stage runs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from vprscale.defaults import as_float, as_int, merge_defaults

DEFAULT_BOW_CONF: dict[str, Any] = {
    # extraction (sift.CONF_KEYS)
    "extractor": "opencv",  # SIFT implementation (sift.EXTRACTORS): opencv or pycolmap
    "rootsift": True,  # Hellinger-normalised SIFT (Arandjelovic & Zisserman 2012)
    "resize_max": 640,  # long side of the grey image in pixels (never upsampled)
    "max_keypoints": 2000,  # keep the strongest (by detector response)
    "contrast_threshold": 0.02,  # OpenCV contrastThreshold (its default 0.04 is too strict here)
    "edge_threshold": 10.0,  # OpenCV edgeThreshold
    # vocabulary (vocabulary.CONF_KEYS)
    "vocabulary_size": 1000,  # K visual words (1000-10000 typical)
    "max_descriptors": 200_000,  # k-means training sample cap (sampled from the seed)
    "kmeans_niter": 20,  # k-means iterations
    "seed": 0,  # k-means initialisation and the descriptor sample
    # verification (verify.CONF_KEYS)
    "verify_top_k": 20,  # bow candidates re-ranked per query
    "ratio": 0.8,  # Lowe's ratio test on descriptor distances
    "geometry": "fundamental",  # fundamental | homography (verify.GEOMETRIES)
    "ransac_threshold": 3.0,  # max residual in resized pixels (MAGSAC++ sigma bound)
    "ransac_confidence": 0.999,
    "ransac_max_iters": 2000,  # RANSAC iterations at most (wrong pairs run them all)
}


def merge_bow_conf(conf: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """:data:`DEFAULT_BOW_CONF` overlaid with ``conf``, validated.

    Raises:
        ValueError: naming an unknown key, or the key and the expected values of a bad value.
    """
    from vprscale.baselines.bow.sift import EXTRACTORS  # light: cv2 loads when a stage runs
    from vprscale.baselines.bow.verify import GEOMETRIES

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
    if merged["max_descriptors"] < merged["vocabulary_size"]:
        raise ValueError(
            f"bow config max_descriptors {merged['max_descriptors']} is smaller than "
            f"vocabulary_size {merged['vocabulary_size']}: k-means needs a sample of at least as "
            "many descriptors as words"
        )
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
