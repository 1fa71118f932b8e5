"""What the paper's benchmarks are, where they come from, and how they are laid out.

Each entry is the default for a dataset ``kind`` in the config; any field can be overridden in
``datasets.<name>`` (``traverses``, ``ground_truth``, ``pairs``). ``pairs`` are
``(reference, query)``: the reference traverse is the database, the query traverse is matched
against it. Frame counts are those of the paper's Table I (Chen et al., ICRA 2017).

Downloads: URLs are the publishers' (or the long-standing public mirrors the field uses).
Checksums are given where known; where ``sha256`` is None the download is not verified and the
download rule logs the digest it computed so that it can be pinned.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class TraverseSpec:
    """One traverse: image files ``root/path/pattern`` in natural sort order."""

    path: str
    pattern: str = "*"
    positions: str | None = None  # CSV relative to the dataset root (x_m,y_m per frame)


@dataclass(frozen=True)
class Download:
    url: str
    filename: str
    sha256: str | None = None


@dataclass(frozen=True)
class DatasetSpec:
    kind: str
    description: str
    condition: str  # the appearance/viewpoint change the benchmark tests
    traverses: dict[str, TraverseSpec]
    ground_truth: dict
    pairs: tuple[tuple[str, str], ...]  # (reference, query) as in the paper
    frames_in_paper: int | None = None
    homepage: str = ""
    downloads: tuple[Download, ...] = ()
    manual: str = ""  # what to fetch by hand when there is no (working) download
    notes: str = ""
    extra: dict = field(default_factory=dict)


_GP = "Image*.jpg"

DATASETS: dict[str, DatasetSpec] = {
    "gardens_point": DatasetSpec(
        kind="gardens_point",
        description="Gardens Point Walking (QUT campus, Brisbane): two day traverses along the "
        "left and right side of a path and one night traverse on the right side.",
        condition="day/night and lateral viewpoint change",
        traverses={
            "day_left": TraverseSpec("day_left", _GP),
            "day_right": TraverseSpec("day_right", _GP),
            "night_right": TraverseSpec("night_right", _GP),
        },
        ground_truth={"type": "frame_aligned", "tolerance": 2},
        pairs=(
            ("day_left", "night_right"),
            ("day_right", "night_right"),
            ("day_left", "day_right"),
        ),
        frames_in_paper=200,
        homepage="https://wiki.qut.edu.au/display/cyphy/Day+and+Night+with+Lateral+Pose+Change+Datasets",
        downloads=(
            Download(
                "https://www.tu-chemnitz.de/etit/proaut/datasets/GardensPoint_Walking.zip",
                "GardensPoint_Walking.zip",
            ),
        ),
        manual="GardensPoint_Walking.zip (VPR_Tutorial's mirror of the QUT release) with folders "
        "day_left/, day_right/, night_right/ of Image000.jpg ... Image199.jpg",
        notes="Frame-index aligned; +-2 frames as in VPR-Bench (VPR_Tutorial uses exact hard "
        "ground truth with a soft band of +-8). The paper matches day_left against night_right.",
    ),
    "nordland": DatasetSpec(
        kind="nordland",
        description="Nordland railway (NRK, Norway): the same 728 km train ride recorded in four "
        "seasons; frames are synchronised across seasons.",
        condition="seasonal change (summer vs winter)",
        traverses={s: TraverseSpec(s, "*.png") for s in ("spring", "summer", "fall", "winter")},
        ground_truth={"type": "frame_aligned", "tolerance": 2, "align": "name"},
        pairs=(("summer", "winter"),),
        frames_in_paper=1900,
        homepage="https://nrkbeta.no/2013/01/15/nordlandsbanen-minute-by-minute-season-by-season/",
        manual="frames extracted from NRK's four season videos (CC BY 3.0), one folder per season "
        "(spring/, summer/, fall/, winter/) with frame-synchronised, identically named PNGs, e.g. "
        "images-00010.png; the 64x32 thumbnails in shared/data/nordland_64x32 follow this layout",
        notes="Same file name = same place: frames are aligned by name (align: name), so a "
        "frame missing from one season drops out instead of shifting the rest. The paper uses a "
        "1900-frame section per season. There is no single publisher archive of extracted "
        "frames, so this dataset needs datasets.<name>.root.",
    ),
    "st_lucia": DatasetSpec(
        kind="st_lucia",
        description="St Lucia multiple times of day (UQ, Brisbane): a car drives the same suburban "
        "route at different times of day.",
        condition="time of day (morning vs afternoon)",
        traverses={
            "100909_0845": TraverseSpec("100909_0845", "*.jpg"),
            "180809_1545": TraverseSpec("180809_1545", "*.jpg"),
        },
        ground_truth={"type": "correspondence", "file": "GT.npz"},
        pairs=(("100909_0845", "180809_1545"),),
        frames_in_paper=1000,
        homepage="https://wiki.qut.edu.au/display/cyphy/St+Lucia+Multiple+Times+of+Day",
        downloads=(
            Download(
                "https://www.tu-chemnitz.de/etit/proaut/datasets/StLucia_small.zip",
                "StLucia_small.zip",
            ),
        ),
        manual="StLucia_small.zip (VPR_Tutorial's subset) with folders 100909_0845/ and "
        "180809_1545/ of JPEGs and GT.npz (GThard, GTsoft); for the full GPS-tagged traverses "
        "give each traverse a positions CSV and ground_truth: {type: positions, threshold_m: ...}",
        notes="The download is VPR_Tutorial's subset with GPS-derived hard/soft ground truth, "
        "not the paper's 1000-frame selection.",
    ),
    "eynsham": DatasetSpec(
        kind="eynsham",
        description="Eynsham (Oxford Mobile Robotics Group, FAB-MAP 2.0): two loops of a 35 km "
        "route through Oxfordshire, panoramic images with GPS.",
        condition="route revisit on the same day (rural and urban roads)",
        traverses={
            "loop1": TraverseSpec("loop1", "*", positions="loop1/positions.csv"),
            "loop2": TraverseSpec("loop2", "*", positions="loop2/positions.csv"),
        },
        ground_truth={"type": "positions", "threshold_m": 40.0},
        pairs=(("loop1", "loop2"),),
        frames_in_paper=4789,
        homepage="https://www.robots.ox.ac.uk/~mobile/",
        manual="the Eynsham images of Cummins & Newman (IJRR 2011), distributed by the Oxford "
        "Mobile Robotics Group on request: split into loop1/ and loop2/ folders, each with "
        "positions.csv (columns x_m,y_m or easting,northing, one row per image in order)",
        notes="No public download is known; the 40 m threshold is our choice (the paper does not "
        "state one).",
    ),
    "synthetic_route": DatasetSpec(
        kind="synthetic_route",
        description="Offline benchmark generated by the workflow: a procedural world rendered "
        "along one route under several conditions (vprscale.synthetic).",
        condition="day/dusk/night/winter/fog and lateral shift, by traverse",
        traverses={},  # from the generator config
        ground_truth={"type": "frame_aligned", "tolerance": 2},
        pairs=(),
        notes="Frame-index aligned: frame i of every traverse is taken at the same route position.",
    ),
    "folder": DatasetSpec(
        kind="folder",
        description="Any local dataset: traverses, ground truth and pairs come from the config.",
        condition="",
        traverses={},
        ground_truth={},
        pairs=(),
    ),
}

WEBCAM_ARCHIVES: dict[str, dict] = {
    "amos": {
        "description": "AMOS, the Archive of Many Outdoor Scenes (Jacobs et al.): images from "
        "thousands of fixed outdoor webcams. SPED (Chen et al. 2017) took 2543 of its cameras, "
        "Feb and Aug 2014, ~500 train + ~50 validation images per camera.",
        "homepage": "http://amos.cse.wustl.edu/",
        "layout": "one folder per camera, files named by capture time YYYYMMDD_HHMMSS.jpg",
        "manual": "download the cameras and months you need from the AMOS site (there is no "
        "single archive file) and set webcams.<name>.root to the folder",
    },
    "synthetic_webcams": {
        "description": "Offline AMOS-style archive generated by the workflow "
        "(vprscale.synthetic), with pitch-black and corrupted files to curate away.",
        "layout": "one folder per camera, YYYYMMDD_HHMMSS.jpg, manifest.json",
    },
}


def dataset_spec(kind: str) -> DatasetSpec:
    """The registry entry for ``kind``; a clear error lists the known kinds."""
    try:
        return DATASETS[kind]
    except KeyError:
        raise ValueError(
            f"unknown dataset kind {kind!r}; expected one of {', '.join(sorted(DATASETS))}"
        ) from None
