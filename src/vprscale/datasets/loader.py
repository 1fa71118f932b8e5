"""Resolve a dataset from its config entry: traverse image lists and ground truth per pair."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vprscale.io import read_json

from . import groundtruth as gt
from .index import IMAGE_SUFFIXES, TraverseIndex, list_images, natural_key  # noqa: F401
from .registry import DatasetSpec, TraverseSpec, dataset_spec


def traverse_specs(dconf: dict) -> dict[str, TraverseSpec]:
    """Traverses of a dataset config entry: the registry's, the generator's, or the config's."""
    spec = dataset_spec(dconf["kind"])
    if "traverses" in dconf:
        return {
            name: TraverseSpec(
                path=t.get("path", name),
                pattern=t.get("pattern", "*"),
                positions=t.get("positions"),
            )
            for name, t in dconf["traverses"].items()
        }
    if spec.kind == "synthetic_route":
        names = dconf.get("generate", {}).get("traverses")
        if names is None:
            from vprscale.synthetic.routes import DEFAULT_ROUTE_CONF

            names = DEFAULT_ROUTE_CONF["traverses"]
        return {n: TraverseSpec(n, "*.png", positions=f"{n}/positions.csv") for n in names}
    return dict(spec.traverses)


def dataset_pairs(dconf: dict) -> list[tuple[str, str]]:
    """``(reference, query)`` pairs to evaluate: the config's ``pairs`` or the paper's."""
    if "pairs" in dconf:
        return [(p["reference"], p["query"]) for p in dconf["pairs"]]
    if dconf["kind"] == "synthetic_route":
        # every other traverse against the first one (the generator's reference, "day")
        first, *rest = traverse_specs(dconf)
        return [(first, t) for t in rest]
    return list(dataset_spec(dconf["kind"]).pairs)


def ground_truth_conf(dconf: dict) -> dict:
    """The registry's ground-truth settings with the config's ``ground_truth`` merged over them."""
    merged = dict(dataset_spec(dconf["kind"]).ground_truth)
    override = dconf.get("ground_truth", {})
    if override.get("type", merged.get("type")) != merged.get("type"):
        merged = {}
    merged.update(override)
    return merged


class DataError(ValueError):
    """The data on disk does not fit the config (counts, alignment, ground truth); names the key."""


@dataclass
class Dataset:
    """A set of named traverses (ordered image lists) and ground truth between them."""

    name: str
    root: Path
    spec: DatasetSpec
    traverses: dict[str, TraverseSpec]
    gt_conf: dict

    def _traverse(self, traverse: str) -> TraverseSpec:
        try:
            return self.traverses[traverse]
        except KeyError:
            raise ValueError(
                f"dataset {self.name!r} has no traverse {traverse!r}; known: "
                f"{', '.join(self.traverses)}"
            ) from None

    def _manifest_images(self, traverse: str) -> list[str] | None:
        """The generator's image list of ``traverse`` (``manifest.json``), or None."""
        path = self.root / "manifest.json"
        if not path.is_file():
            return None
        manifest = read_json(path)
        entry = manifest.get("traverses", {}).get(traverse) if isinstance(manifest, dict) else None
        if not isinstance(entry, dict) or "images" not in entry:
            return None
        return list(entry["images"])

    def index(self, traverse: str) -> TraverseIndex:
        """The frames of ``traverse``: the manifest's list, or the folder's images in natural order.

        See :mod:`vprscale.datasets.index` for what counts as an image. Raises naming the config
        key when the folder does not exist or holds no images, or when a manifest lists a file
        that is missing.
        """
        t = self._traverse(traverse)
        listed = self._manifest_images(traverse)
        if listed is not None:
            paths = [self.root / rel for rel in listed]
            missing = [p for p in paths if not p.is_file()]
            if missing:
                raise FileNotFoundError(
                    f"dataset {self.name!r}: {self.root / 'manifest.json'} lists {len(missing)} "
                    f"frame(s) of traverse {traverse!r} that are missing, e.g. {missing[0]} "
                    f"(regenerate the dataset: delete {self.root / 'manifest.json'})"
                )
            if not paths:
                raise FileNotFoundError(
                    f"dataset {self.name!r}: {self.root / 'manifest.json'} lists no frames of "
                    f"traverse {traverse!r}"
                )
            return TraverseIndex.from_paths(self.name, traverse, self.root, paths, "manifest")
        folder = self.root / t.path
        key = f"datasets.{self.name}"
        if not folder.is_dir():
            raise FileNotFoundError(
                f"dataset {self.name!r}: traverse folder {folder} does not exist (set {key}.root "
                f"to the dataset folder, or {key}.traverses.{traverse}.path to the folder of "
                f"traverse {traverse!r} under the root)"
            )
        paths = list_images(folder, t.pattern)
        if not paths:
            raise FileNotFoundError(
                f"dataset {self.name!r}: no images matching {t.pattern!r} in {folder} (config "
                f"key {key}.traverses.{traverse}.pattern)"
            )
        return TraverseIndex.from_paths(self.name, traverse, self.root, paths, "listing")

    def images(self, traverse: str) -> list[Path]:
        """Image files of ``traverse`` in frame order (see :meth:`index`)."""
        return self.index(traverse).paths()

    def positions_file(self, traverse: str) -> Path | None:
        t = self._traverse(traverse)
        return None if t.positions is None else self.root / t.positions

    def positions(self, traverse: str, n_images: int | None = None) -> np.ndarray:
        """``(n_frames, 2)`` positions in metres of ``traverse`` (needs a positions CSV)."""
        path = self.positions_file(traverse)
        if path is None:
            raise ValueError(
                f"dataset {self.name!r}: traverse {traverse!r} has no positions file (set "
                f"datasets.{self.name}.traverses.{traverse}.positions)"
            )
        xy = gt.read_positions(path)
        n = len(self.index(traverse)) if n_images is None else n_images
        if len(xy) != n:
            raise DataError(
                f"{path}: {len(xy)} positions but {n} images in traverse {traverse!r} of dataset "
                f"{self.name!r} (one row per frame, in frame order)"
            )
        return xy

    def correspondence_file(self, reference: str, query: str) -> Path:
        path = Path(self.gt_conf["file"].format(reference=reference, query=query))
        return path if path.is_absolute() else self.root / path

    def ground_truth_files(self, reference: str, query: str) -> list[Path]:
        """The files the ground truth of a pair is read from (correspondences or positions)."""
        kind = self.gt_conf.get("type")
        if kind == "correspondence":
            return [self.correspondence_file(reference, query)]
        if kind == "positions":
            return [p for t in (reference, query) if (p := self.positions_file(t)) is not None]
        return []

    def ground_truth(
        self,
        reference: str,
        query: str,
        reference_index: TraverseIndex | None = None,
        query_index: TraverseIndex | None = None,
    ) -> gt.GroundTruth:
        """Ground truth shaped ``(n_query_frames, n_reference_frames)``, checked.

        The frames are those of the indexes given (default: :meth:`index`). Raises
        :class:`DataError` naming the pair when frame-aligned traverses differ in length
        (``align: index``) or share no file name (``align: name``), and when no query has a
        true match at all.
        """
        ref_idx = reference_index if reference_index is not None else self.index(reference)
        q_idx = query_index if query_index is not None else self.index(query)
        conf = self.gt_conf
        kind = conf.get("type")
        n_q, n_r = len(q_idx), len(ref_idx)
        pair = f"dataset {self.name!r}, reference {reference!r} -> query {query!r}"
        key = f"datasets.{self.name}.ground_truth"
        if kind == "frame_aligned":
            tol, soft = int(conf["tolerance"]), conf.get("soft_tolerance")
            align = conf.get("align", "index")
            if align == "name":
                result = gt.frame_aligned_by_name(q_idx.names(), ref_idx.names(), tol, soft)
                if result.n_aligned == 0:
                    raise DataError(
                        f"{pair}: aligning frames by file name, no query file name occurs in the "
                        f"reference traverse (e.g. query {q_idx.images[0]!r}, reference "
                        f"{ref_idx.images[0]!r}); check {key}.align"
                    )
                truth = result.ground_truth
            elif align == "index":
                if n_q != n_r:
                    raise DataError(
                        f"{pair}: frame-aligned ground truth (frame i = frame i) needs traverses "
                        f"of equal length, but reference {reference!r} has {n_r} frames and "
                        f"query {query!r} has {n_q}; restore the missing frames, or set "
                        f"{key}.align: name to align frames by file name"
                    )
                truth = gt.frame_aligned(n_q, n_r, tol, soft)
            else:
                raise DataError(f"{key}.align must be 'index' or 'name', got {align!r}")
        elif kind == "positions":
            truth = gt.from_positions(
                self.positions(query, n_q),
                self.positions(reference, n_r),
                float(conf["threshold_m"]),
                conf.get("soft_threshold_m"),
            )
        elif kind == "correspondence":
            truth = gt.read_correspondences(self.correspondence_file(reference, query), n_q, n_r)
        else:
            raise ValueError(
                f"{key}.type must be frame_aligned, positions or correspondence, got {kind!r}"
            )
        if not truth.has_match().any():
            raise DataError(
                f"{pair}: no query has a true match under the ground truth ({truth.description}, "
                f"{n_q} queries x {n_r} references); every metric would be 0. Check {key}"
            )
        return truth


def dataset_root(name: str, dconf: dict, resources: str | Path = "resources") -> Path:
    """The folder a dataset is read from: ``root`` if set, else where the workflow puts it."""
    if dconf.get("root"):
        return Path(dconf["root"])
    return Path(resources) / "datasets" / name


def load_dataset(name: str, dconf: dict, resources: str | Path = "resources") -> Dataset:
    """The dataset ``name`` described by its (validated) config entry ``dconf``."""
    spec = dataset_spec(dconf["kind"])
    return Dataset(
        name=name,
        root=dataset_root(name, dconf, resources),
        spec=spec,
        traverses=traverse_specs(dconf),
        gt_conf=ground_truth_conf(dconf),
    )
