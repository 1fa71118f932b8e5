"""Steps 3 and 4 of the bag-of-words: tf-idf vectors of a traverse, and their cosine matches.

Rules ``bow_encode`` (:func:`bow_encode`: hard word assignment, tf-idf, L2 normalisation -> one
``(K,)`` vector per frame; the idf is fitted on the reference traverse only) and ``match_bow``
(:func:`match_bow`: cosine similarity of a query's and its reference's vectors, method ``bow``).
:func:`load_bow` reads the vector file (layout in the package docstring).
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vprscale.baselines.bow.sift import DESCRIPTOR_DIM, open_sift
from vprscale.baselines.bow.vocabulary import fingerprint, load_vocabulary
from vprscale.io import save_npz
from vprscale.log import logger
from vprscale.match.matchfile import Matches, match_descriptors, save_matches

# the merged bow conf's keys that encoding and matching read: none (match_bow reads only the
# config's matching: block, as conf["matching"])
CONF_KEYS: tuple[str, ...] = ()
_ENCODE_BLOCK = 64  # frames per block of word assignment


# --------------------------------------------------------------------------- tf-idf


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


def count_words(h5, centroids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Word counts of every frame of an open descriptor file (:func:`assign_words`, in blocks
    of frames): ``(counts (N, K) int32, keypoints per frame (N,) int32)``."""
    import faiss

    k = centroids.shape[0]
    index = faiss.IndexFlatL2(DESCRIPTOR_DIM)
    index.add(centroids)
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
    return counts, n_kp


@dataclass
class BowVectors:
    """A BoW vector file in memory (see the package docstring)."""

    vectors: np.ndarray  # (N, K) float32
    n_keypoints: np.ndarray  # (N,) int32
    idf: np.ndarray  # (K,) float32
    document_frequency: np.ndarray  # (K,) int32
    meta: dict


def load_bow(path: str | Path) -> BowVectors:
    """Read a BoW vector file written by :func:`bow_encode`."""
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


def _reference_idf(idf_file: str, vocabulary: str, vocabulary_fingerprint: str):
    """``(idf, document frequency)`` of a reference traverse's BoW file, checked to be a
    reference's and to come from ``vocabulary``."""
    ref = load_bow(idf_file)
    if ref.meta.get("vocabulary_fingerprint") != vocabulary_fingerprint:
        raise ValueError(
            f"idf file {idf_file} was encoded with another vocabulary than {vocabulary}"
        )
    if ref.meta.get("role") != "reference":
        raise ValueError(f"idf file {idf_file} is not a reference traverse's BoW file")
    return ref.idf, ref.document_frequency


def bow_encode(conf: Mapping[str, Any], inputs: Mapping[str, str], output: str) -> np.ndarray:
    """Rule ``bow_encode``: tf-idf BoW vectors of every frame of one traverse -> ``output``.

    ``conf``: nothing (:data:`CONF_KEYS` is empty: encoding has no knobs of its own).
    ``inputs``: ``sift``, the traverse's descriptor file (:mod:`.sift`); ``vocabulary``, its
    reference's vocabulary (:mod:`.vocabulary`); and for a *query* traverse only ``idf``, the
    reference's BoW file, whose idf is used (so the query never fits anything; it must come from
    the same vocabulary). Without ``idf`` the traverse is a *reference*: its own frames fit the
    idf (:func:`compute_idf`), stored in the output. ``output``: the BoW vector file (``.npz``).

    Returns:
        ``(N, K)`` float32 vectors in frame order (all-zero for a frame without keypoints).
    """
    descriptor_h5, vocabulary_npz = inputs["sift"], inputs["vocabulary"]
    idf_from = inputs.get("idf")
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
    with open_sift(descriptor_h5) as h5:
        kind = str(h5.attrs["descriptor"])
        if kind != vmeta["descriptor"]:
            raise ValueError(
                f"{descriptor_h5} holds {kind} descriptors but the vocabulary {vocabulary_npz} "
                f"was fitted on {vmeta['descriptor']}"
            )
        images = json.loads(h5.attrs["images"])
        extract_conf = json.loads(h5.attrs["conf"])
        n = int(h5.attrs["n_images"])
        counts, n_kp = count_words(h5, centroids)
    if idf_from is None:
        idf, df = compute_idf(counts)
        role, source = "reference", "self"
    else:
        idf, df = _reference_idf(idf_from, vocabulary_npz, vmeta["fingerprint"])
        role, source = "query", str(idf_from)
    vectors = tfidf(counts, idf)
    meta = {
        "method": "bow",
        "role": role,
        "descriptor": kind,
        "vocabulary_size": k,
        "vocabulary_fingerprint": vmeta["fingerprint"],
        "idf_fingerprint": fingerprint(idf),
        "idf_source": source,
        "descriptor_file": str(descriptor_h5),
        "n_images": n,
        "images": images,
        "extraction": extract_conf,  # as the descriptor file records it
    }
    save_npz(
        output,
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
        output,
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


def match_bow(conf: Mapping[str, Any], inputs: Mapping[str, str], output: str) -> Matches:
    """Rule ``match_bow``: :func:`bow_match` of two BoW vector files -> a match file
    (:func:`vprscale.match.matchfile.save_matches`).

    ``conf``: ``matching``, the config's ``matching:`` block (``mode``, ``k``, ``chunk_size``).
    ``inputs``: ``query`` and ``reference``, the two traverses' BoW vector files (both encoded
    with the reference's vocabulary and idf). ``output``: the match file (``bow.npz``).

    Raises ``ValueError`` unless the query was encoded with the reference's vocabulary and idf.
    """
    query_bow, reference_bow = inputs["query"], inputs["reference"]
    query, reference = load_bow(query_bow), load_bow(reference_bow)
    for key in ("vocabulary_fingerprint", "idf_fingerprint"):
        if query.meta.get(key) != reference.meta.get(key):
            raise ValueError(
                f"query {query_bow} and reference {reference_bow} differ in {key} "
                "(encode the query with the reference's BoW file as its idf input)"
            )
    t0 = time.perf_counter()
    meta = {
        "vocabulary_size": reference.meta["vocabulary_size"],
        "descriptor": reference.meta["descriptor"],
        "vocabulary_fingerprint": reference.meta["vocabulary_fingerprint"],
    }
    matches = bow_match(query.vectors, reference.vectors, conf["matching"], meta)
    logger.info(
        "bow: %s x %s in %.2f s -> %s",
        query.vectors.shape,
        reference.vectors.shape,
        time.perf_counter() - t0,
        output,
    )
    save_matches(output, matches)
    return matches
