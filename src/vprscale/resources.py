"""What a job asks of the machine: ``resources: mem_mb`` of the heavy rules, estimated from the
plan before the first job, so that a profile (profiles/workstation, profiles/slurm) can place them.

Each estimate is an upper bound of the job's peak resident memory, summed from what its stage
holds at once (README, "The full reproduction on a GPU or a cluster", has the table):

- a Python process with numpy, h5py, scipy and OpenCV (:data:`PROCESS_MB`, which under a cluster
  executor includes the Snakemake that runs the job), plus torch for the stages that run a
  network (:data:`TORCH_MB`); measured on this machine (peak RSS after the imports: 62 MiB for
  the numpy stack, 253 MiB with torch, 336 MiB for Snakemake with the plan), then rounded up;
- a network's parameters, activations and features from its layer list
  (:func:`network_profile`, no torch needed): training keeps weights, gradients, SGD momentum and
  a checkpoint copy (and ``best.pt``'s), and every layer output of a batch with its gradient;
  extraction keeps one batch's input, activations and features (and their float copies);
- a pair's similarity or difference matrices (queries x references float32, a few at once:
  SeqSLAM's enhanced copy, the saved match file, the evaluation's sorted scores) from the frame
  counts (:meth:`vprscale.plan.Plan.frame_count`: a local traverse's indexed frames, a generated
  one's ``n_frames``, a downloaded one's count in the paper);
- the encoders' chunks (``cnn.encode_chunk`` images of the largest map they read), the cnn
  match's reference descriptors, the bag-of-words k-means sample;

times :data:`SLACK` for the allocator and temporaries. None of this changes what a job computes:
Snakemake only schedules by it (a local run without ``--resources`` ignores it).

The ``gpu`` resource (``gpu=1``) is declared by ``train_model``, the one stage that moves its
network to CUDA (:func:`vprscale.deep.train.distributed.setup_distributed`: ``cuda`` whenever
torch sees a device, else the CPU). It is the name snakemake-executor-plugin-slurm reads
(``--gpus=1`` on sbatch) and what ``--resources gpu=N`` caps on a workstation. Feature
extraction and the figures that run a network stay on the CPU (in-process, 2 threads).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from vprscale.plan import Plan

MB = 1_000_000  # Snakemake's mem_mb is in megabytes
FLOAT = 4  # bytes of a float32
PROCESS_MB = 400  # a job's Python (and its Snakemake under a cluster executor), numpy stack
TORCH_MB = 300  # torch imported, its allocator and thread pools, on top of PROCESS_MB
SLACK = 1.3  # allocator fragmentation and the temporaries not counted
MIN_MB = 1000  # no job asks for less
LOADER_WORKER_MB = 300  # one data-loader process of training (a forked torch process)
CHECKPOINT_COPIES = 5  # weights, gradients, momentum, a checkpoint's copy, best.pt's copy
MATRIX_COPIES = 6  # queries x references float32 matrices a matching stage holds at once
HOLDOUT_CONDITIONS = 5  # day, dusk, night, winter, fog: a held-out place's images
HOLDOUT_CAP_MB = 4000  # what a model's held-out places can reach at most (they are sampled)


@dataclass(frozen=True)
class NetProfile:
    """One network at one input size: ``params`` (count), ``flops`` of one image's forward pass
    (2 x multiply-adds of its convolutions and fully connected layers), ``activations`` (floats
    of every layer output of one image: what backpropagation keeps) and ``features`` (floats
    per image of each feature layer, conv layers as C x H x W)."""

    params: int
    flops: int
    activations: int
    features: dict[str, int]

    @property
    def param_mb(self) -> float:
        return self.params * FLOAT / MB


@lru_cache(maxsize=64)
def network_profile(network: str, input_size: int, num_classes: int | None = None) -> NetProfile:
    """Walk ``network``'s layer list (:data:`vprscale.deep.nets.NETWORKS`) at ``input_size``:
    sizes as Caffe computes them (convolutions floor, pooling rounds up)."""
    from vprscale.deep.nets import NETWORKS
    from vprscale.deep.nets.alexnet import FC, LRN, Conv, Pool

    spec = NETWORKS[network]
    classes = spec.num_classes if num_classes is None else int(num_classes)
    channels, side = 3, int(input_size)
    params = flops = activations = 0
    features = {}
    for layer in spec.layers:
        if isinstance(layer, Conv):
            side = (side + 2 * layer.pad - layer.kernel) // layer.stride + 1
            fan_in = channels // layer.group * layer.kernel**2
            params += layer.out * fan_in + layer.out
            flops += 2 * layer.out * fan_in * side * side
            channels = layer.out
        elif isinstance(layer, FC):
            fan_in = channels * side * side
            out = classes if layer.out is None else layer.out
            params += fan_in * out + out
            flops += 2 * fan_in * out
            channels, side = out, 1
        elif isinstance(layer, Pool):
            side = math.ceil((side - layer.kernel) / layer.stride) + 1
        size = channels * side * side
        activations += size * (2 if isinstance(layer, LRN) else 1)  # LRN keeps its scale too
        if isinstance(layer, Conv | FC) and layer.name in spec.feature_layers:
            features[layer.name] = size
    return NetProfile(params, flops, activations, features)


def _mb(nbytes: float, torch: bool = False) -> int:
    """A job's mem_mb: the process (and torch), plus ``nbytes`` with slack, rounded up to 100."""
    base = PROCESS_MB + (TORCH_MB if torch else 0)
    total = base + SLACK * nbytes / MB
    return max(MIN_MB, int(math.ceil(total / 100.0)) * 100)


class JobResources:
    """One method per heavy rule, named like the rule (as :class:`vprscale.plan.Plan`'s conf
    methods), taking the job's wildcards and returning its ``mem_mb``."""

    def __init__(self, plan: Plan):
        self.plan = plan

    # ---- what the estimates are made of ------------------------------------------------------
    def profile(self, model: str) -> NetProfile:
        spec = self.plan.models[model]
        return network_profile(spec.network, spec.input_size, spec.num_classes)

    def frames(self, dataset: str, traverse: str) -> int:
        return self.plan.frame_count(dataset, traverse)

    def _matrix(self, dataset: str, reference: str, query: str, copies=MATRIX_COPIES) -> float:
        return copies * self.frames(dataset, reference) * self.frames(dataset, query) * FLOAT

    def descriptor_floats(self, model: str, label: str, encoder: str) -> int:
        """Floats per image of a cnn row: a layer's activations (encoder ``none``) or the
        encoder's descriptor (multiscale: sum of S^2 cells x C; holistic: C or its whitened
        dims; crosslayer: pca_dim x the second layer's C); an encoder of your own: its
        layers' activations (an upper bound)."""
        prof = self.profile(model)
        layers = label.split("+")
        maps = [prof.features.get(x, 0) for x in layers]
        if encoder == "none":
            return sum(maps)
        spec = self.plan.encoders[encoder]
        conv = [self._channels(model, x) for x in layers]
        if spec.type == "multiscale":
            return sum(conv) * sum(s * s for s in spec.conf.get("levels", (1, 2, 3, 4)))
        if spec.type == "holistic":
            return int(spec.conf.get("whiten") or 0) or sum(conv)
        if spec.type == "crosslayer":
            return int(spec.conf.get("pca_dim", 32)) * conv[-1]
        return sum(maps)

    def _channels(self, model: str, layer: str) -> int:
        from vprscale.deep.nets import NETWORKS
        from vprscale.deep.nets.alexnet import Conv

        spec = NETWORKS[self.plan.models[model].network]
        return next((x.out for x in spec.layers if isinstance(x, Conv) and x.name == layer), 0)

    def _largest_map(self, model: str, encoder: str) -> int:
        """Floats per image of the largest layer an encoder reads for ``model``."""
        prof = self.profile(model)
        labels = self.plan.encoders[encoder].layers.get(model) or []
        return max(
            (prof.features.get(x, 0) for lab in labels for x in lab.split("+")),
            default=max(prof.features.values()),
        )

    # ---- deep.smk ----------------------------------------------------------------------------
    def curate(self) -> int:
        """Images decoded one at a time per thread, each camera's 16x16 thumbnails."""
        return 2000

    def init_model(self, model: str) -> int:
        """The network, and a caffemodel read whole and parsed (two more copies)."""
        return _mb(3 * self.profile(model).params * FLOAT, torch=True)

    def train_model(self, model: str, threads: int = 2) -> int:
        """Weights, gradients, momentum and checkpoint copies; a batch's layer outputs and their
        gradients with its input (on the CPU: on a GPU these lie in GPU memory, so this is the
        CPU run's bound); the data-loader processes (threads - 1); held-out places."""
        spec, conf = self.plan.models[model], self.plan.train_confs[model]
        prof = self.profile(model)
        state = CHECKPOINT_COPIES * prof.params * FLOAT
        per_image = 3 * spec.input_size**2 + 2 * prof.activations
        batch = int(conf["batch_size"]) * per_image * FLOAT
        workers = max(0, int(threads) - 1) * LOADER_WORKER_MB * MB
        holdout = 0.0
        if self.plan.holdout_file(spec.train_on):
            name = self.plan.subsets.get(spec.train_on, {}).get("archive", spec.train_on)
            cameras = int(self.plan.webcams[name]["generate"]["holdout_cameras"])
            images = cameras * HOLDOUT_CONDITIONS * 3 * spec.input_size**2 * FLOAT
            holdout = min(images, HOLDOUT_CAP_MB * MB)
        return _mb(state + batch + workers + holdout, torch=True)

    def extract_features(self, model: str) -> int:
        """The network; one batch's input and layer outputs; its features and their copies
        (the float cast, the storage dtype) and the HDF5 chunk being compressed."""
        prof = self.profile(model)
        batch = int(self.plan.config["cnn"]["batch_size"])
        per_image = 3 * self.plan.models[model].input_size ** 2 + prof.activations
        features = 3 * sum(prof.features.values())
        return _mb((prof.params + batch * (per_image + features)) * FLOAT, torch=True)

    # ---- encoders.smk ------------------------------------------------------------------------
    def encode(self, encoder: str, model: str) -> int:
        """One chunk (``cnn.encode_chunk`` images) of the largest map, read, cast and pooled
        (4 copies), and the chunk's descriptors."""
        chunk = int(self.plan.config["cnn"]["encode_chunk"])
        return _mb(4 * chunk * self._largest_map(model, encoder) * FLOAT)

    def fit_encoder(self, encoder: str, model: str) -> int:
        """A chunk as :meth:`encode`, and the PCA's sample (``pca_samples`` local features of
        the 3 x 3 neighbourhood of the first layer), its centred copy and covariance."""
        conf = self.plan.encoders[encoder].conf
        samples = int(conf.get("pca_samples", 0) or 0)
        labels = self.plan.encoders[encoder].layers.get(model) or ["conv5"]
        dims = 9 * max(self._channels(model, lab.split("+")[0]) for lab in labels)
        sample = (2 * samples * dims + dims * dims) * FLOAT
        chunk = int(self.plan.config["cnn"]["encode_chunk"])
        return _mb(4 * chunk * self._largest_map(model, encoder) * FLOAT + sample)

    # ---- match.smk ---------------------------------------------------------------------------
    def match_cnn(self, dataset: str, reference: str, query: str, model: str) -> int:
        """The largest row: the reference's descriptors, a chunk of query rows
        (``matching.chunk_size``) and the similarity matrix with its saved copy."""
        n_ref = self.frames(dataset, reference)
        chunk = min(int(self.plan.config["matching"]["chunk_size"]), self.frames(dataset, query))
        widest = max(
            self.descriptor_floats(model, layer, encoder)
            for layer, encoder in self.plan.model_rows[model]
        )
        descriptors = (n_ref + chunk) * widest * FLOAT
        return _mb(descriptors + self._matrix(dataset, reference, query, copies=2))

    def match_sequence(self, dataset: str, reference: str, query: str) -> int:
        return _mb(self._matrix(dataset, reference, query))

    # ---- baselines.smk -----------------------------------------------------------------------
    def pair_matrix(self, dataset: str, reference: str, query: str) -> int:
        """A stage that holds a pair's queries x references matrices (SeqSLAM, SAD, BoW, the
        evaluation and the similarity figure)."""
        return _mb(self._matrix(dataset, reference, query))

    sad_difference = openseqslam_difference = pair_matrix
    match_seqslam = match_seqslam_improved = match_sad = pair_matrix
    match_bow = verify_bow = pair_matrix

    def bow_vocabulary(self, dataset: str, reference: str) -> int:
        """The k-means sample (``bow.max_descriptors`` x 128), its float copy and the
        centroids."""
        bow = self.plan.bow
        sample = 2 * int(bow["max_descriptors"]) * 128 + int(bow["vocabulary_size"]) * 128
        return _mb(sample * FLOAT)

    def bow_encode(self, dataset: str, traverse: str) -> int:
        """Every frame's tf-idf vector (dense, ``vocabulary_size``), twice."""
        vectors = 2 * self.frames(dataset, traverse) * int(self.plan.bow["vocabulary_size"])
        return _mb(vectors * FLOAT)

    # ---- eval.smk ----------------------------------------------------------------------------
    evaluate = evaluate_cnn = evaluate_sequence = similarity_figure = pair_matrix

    def network_figure(self, model: str) -> int:
        """The network and the pool of images searched for patches, with their layer outputs
        (``figures.internals.max_images`` frames)."""
        prof = self.profile(model)
        images = int(self.plan.config["figures"]["internals"]["max_images"])
        per_image = 3 * self.plan.models[model].input_size ** 2 + prof.activations
        return _mb((prof.params + images * per_image) * FLOAT, torch=True)

    def heatmap_figure(self, dataset: str, reference: str, query: str) -> int:
        """Every cnn model, one at a time, on a few frames."""
        largest = max((self.profile(m).params for m in self.plan.cnn_models), default=0)
        return _mb(2 * largest * FLOAT, torch=True)
