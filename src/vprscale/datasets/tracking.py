"""What the workflow checks and fingerprints about the data before the first job runs.

:func:`check_inputs` is called when the DAG is built. For every dataset read from a local folder
(``root:``) it lists the traverses that the pairs use, builds the ground truth of every pair (which
reads correspondence and positions files and checks counts and alignment) and returns the
fingerprints that the workflow hands to its rules as parameters:

- one per traverse (its files' names, sizes and modification times; the params of
  ``index_traverse``), so an edited, added or removed image reruns that traverse's index and
  exactly what depends on it;
- one per pair over its ground-truth files (the params of ``ground_truth``, beside the files as
  declared inputs), so a replaced correspondence or positions file reruns that pair's ground
  truth and evaluation even when the new file is older than the results.

Generated and downloaded datasets are tracked by their ``manifest.json`` (an input of the index
rule) and checked by the same code when their index and ground-truth jobs run. Every problem
raises :class:`vprscale.config.ConfigError` naming the config key, the file (and the row) and the
pair.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from vprscale.config import ConfigError

from .index import files_fingerprint, fingerprint
from .loader import dataset_pairs, load_dataset


@dataclass
class InputState:
    """Fingerprints of the local inputs, keyed by (dataset, traverse) and (dataset, ref, query)."""

    traverses: dict[tuple[str, str], str] = field(default_factory=dict)
    ground_truth_files: dict[tuple[str, str, str], list[str]] = field(default_factory=dict)
    ground_truth: dict[tuple[str, str, str], str] = field(default_factory=dict)
    summaries: dict[tuple[str, str, str], str] = field(default_factory=dict)
    archives: dict[str, str] = field(default_factory=dict)
    frames: dict[tuple[str, str], int] = field(default_factory=dict)  # (dataset, traverse)

    def archive_fingerprint(self, archive: str) -> str:
        """The fingerprint of a local webcam archive ("" for a generated one)."""
        return self.archives.get(archive, "")

    def traverse_fingerprint(self, dataset: str, traverse: str) -> str:
        """The fingerprint of a local traverse ("" for generated or downloaded datasets)."""
        return self.traverses.get((dataset, traverse), "")

    def pair_files(self, dataset: str, reference: str, query: str) -> list[str]:
        return self.ground_truth_files.get((dataset, reference, query), [])

    def pair_fingerprint(self, dataset: str, reference: str, query: str) -> str:
        return self.ground_truth.get((dataset, reference, query), "")


def check_inputs(config: dict) -> InputState:
    """Check every local dataset of a validated config and fingerprint its files (see module)."""
    state = InputState()
    for name, dconf in config["datasets"].items():
        if dconf.get("root"):
            _check_local_dataset(name, dconf, state)
    for name, wconf in config.get("webcams", {}).items():
        if wconf.get("root"):
            files = archive_files(wconf["root"])
            if not files:
                raise ConfigError(
                    f"config key webcams.{name}.root: {wconf['root']} holds no camera folders "
                    f"with files (expected one folder per camera)"
                )
            state.archives[name] = fingerprint(files)
    return state


def archive_files(root: str | Path) -> list[tuple[str, int, int]]:
    """(camera/file, size, mtime_ns) of every non-hidden file in the camera folders of ``root``."""
    root = Path(root)
    entries = []
    for camera in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        for f in sorted(camera.iterdir()):
            if f.is_file() and not f.name.startswith("."):
                st = f.stat()
                entries.append((f"{camera.name}/{f.name}", st.st_size, st.st_mtime_ns))
    return entries


def _check_local_dataset(name: str, dconf: dict, state: InputState) -> None:
    ds = load_dataset(name, dconf)
    pairs = dataset_pairs(dconf)
    indexes = {}
    for traverse in dict.fromkeys(t for pair in pairs for t in pair):
        try:
            indexes[traverse] = ds.index(traverse)
        except (OSError, ValueError) as err:
            raise ConfigError(f"config key datasets.{name}.traverses.{traverse}: {err}") from None
        state.traverses[name, traverse] = indexes[traverse].fingerprint
        state.frames[name, traverse] = len(indexes[traverse])
    for reference, query in pairs:
        try:
            truth = ds.ground_truth(reference, query, indexes[reference], indexes[query])
        except (OSError, ValueError) as err:
            raise ConfigError(f"config key datasets.{name}.ground_truth: {err}") from None
        files = [str(p) for p in ds.ground_truth_files(reference, query)]
        state.ground_truth_files[name, reference, query] = files
        state.ground_truth[name, reference, query] = files_fingerprint(files)
        state.summaries[name, reference, query] = truth.description
