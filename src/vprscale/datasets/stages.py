"""Workflow stages of the data layer: index a traverse, build a pair's ground truth.

    dataset folder or manifest -> results/index/{dataset}/{traverse}.json      (image list)
    two indexes + ground-truth files -> results/groundtruth/{dataset}/{ref}/{query}.npz

Every later stage reads its frames from the index and its ground truth from the ``.npz``, so the
numbers of one run always come from one list of frames.
"""

from __future__ import annotations

from pathlib import Path

from vprscale.log import logger

from .groundtruth import save_ground_truth
from .index import TraverseIndex, load_index, save_index
from .loader import Dataset, load_dataset


def _dataset(conf: dict) -> Dataset:
    """The dataset of a stage's conf (``dataset``, ``kind``, ``root``, ``traverses``,
    ``ground_truth``): only the traverses and settings that the stage depends on."""
    return load_dataset(
        conf["dataset"],
        {
            "kind": conf["kind"],
            "root": conf["root"],
            "traverses": conf["traverses"],
            "ground_truth": conf.get("ground_truth", {}),
        },
    )


def index_traverse(conf: dict, inputs: dict, output: str | Path) -> TraverseIndex:
    """Rule ``index_traverse``: list the frames of one traverse (manifest or folder).

    conf: ``dataset``, ``traverse``, ``kind``, ``root``, ``path``, ``pattern`` and
    ``fingerprint`` (of a root: folder's files, a rerun trigger only); inputs: the dataset's
    manifest, if generated or downloaded; output: ``results/index/{dataset}/{traverse}.json``.
    """
    traverse = conf["traverse"]
    ds = _dataset(
        {**conf, "traverses": {traverse: {"path": conf["path"], "pattern": conf["pattern"]}}}
    )
    index = ds.index(traverse)
    logger.info(
        "%s/%s: %d frames from the %s of %s (fingerprint %s)",
        ds.name,
        traverse,
        len(index),
        "generator's manifest" if index.source == "manifest" else "folder listing",
        ds.root,
        index.fingerprint,
    )
    save_index(output, index)
    return index


def ground_truth(conf: dict, inputs: dict, output: str | Path) -> None:
    """Rule ``ground_truth``: the ground truth of one pair over the frames of its two indexes,
    checked.

    conf: ``dataset``, ``reference``, ``query``, ``kind``, ``root``, ``ground_truth`` (merged
    over the registry's), ``traverses`` (the pair's two: ``path``, ``pattern``, ``positions``)
    and ``fingerprint`` (of its files, a rerun trigger only); inputs: ``reference`` and ``query``
    (their indexes) and ``files`` (correspondence or positions files), if any.
    """
    ds = _dataset(conf)
    dataset, reference, query = ds.name, conf["reference"], conf["query"]
    ref_idx, q_idx = load_index(inputs["reference"]), load_index(inputs["query"])
    truth = ds.ground_truth(reference, query, ref_idx, q_idx)
    meta = {
        "dataset": dataset,
        "reference": reference,
        "query": query,
        "reference_fingerprint": ref_idx.fingerprint,
        "query_fingerprint": q_idx.fingerprint,
        "conf": ds.gt_conf,
        "files": [str(p) for p in ds.ground_truth_files(reference, query)],
    }
    if ds.gt_conf.get("type") == "frame_aligned" and ds.gt_conf.get("align") == "name":
        reference_names = set(ref_idx.names())
        missing = [n for n in q_idx.names() if n not in reference_names]
        meta["missing_in_reference"] = missing
        if missing:
            logger.warning(
                "%s %s -> %s: %d query frame(s) have no reference frame of the same name and no "
                "match: %s",
                dataset,
                reference,
                query,
                len(missing),
                ", ".join(missing[:10]) + (" ..." if len(missing) > 10 else ""),
            )
    n_match = int(truth.has_match().sum())
    logger.info(
        "%s %s -> %s: %s; %d queries x %d references, %d queries with a true match",
        dataset,
        reference,
        query,
        truth.description,
        truth.shape[0],
        truth.shape[1],
        n_match,
    )
    save_ground_truth(output, truth, meta)
