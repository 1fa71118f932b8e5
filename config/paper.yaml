# The full reproduction of Chen et al., "Deep Learning Features at Scale for Visual Place
# Recognition" (ICRA 2017): SPED curated from AMOS, AMOSNet and HybridNet trained with the paper's
# schedule at 227 px, CaffeNet and PlaceNet from their published weights, every layer and encoder,
# on the four benchmarks of the paper's Table I, beside the pixel, SeqSLAM and bag-of-words
# baselines. Meant for a GPU (README, "The full reproduction on a GPU or a cluster"):
#
#   snakemake --profile profiles/workstation --configfile config/paper.yaml   # one GPU
#   snakemake --profile profiles/slurm --configfile config/paper.yaml         # SLURM
#
# Local data (no public archive; the three keys below are placeholders under data/): set each
# `root:` to your copy, or pass it on the command line, e.g.
#   --config webcams='{sped: {kind: amos, root: /data/amos}}'
# A root that does not exist stops the run before the first job, naming the key to set.
# - webcams.sped.root: an AMOS copy (obtained by request), one folder per camera of
#   YYYYMMDD_HHMMSS.jpg files covering February and August 2014; SPED kept 2,543 cameras;
# - datasets.nordland.root: spring/ summer/ fall/ winter/ of frame-synchronised PNGs (the paper
#   uses a 1,900-frame section of summer and winter);
# - datasets.eynsham.root: loop1/ and loop2/ with a positions.csv each.
# Gardens Point and St Lucia, and the CaffeNet and Places205 weights, are downloaded into
# resources/ (a dead link stops with the file to fetch by hand and the key that takes it).
datasets:
  gardens_point:                  # downloaded; the paper's day_left -> night_right and the two
    kind: gardens_point           # other pairs of the registry, +-2 frames
  st_lucia:                       # downloaded (VPR_Tutorial's subset): 100909_0845 -> 180809_1545,
    kind: st_lucia                # GT.npz correspondences
  nordland:
    kind: nordland
    root: data/nordland           # placeholder: set to your copy
    ground_truth: {type: frame_aligned, tolerance: 2, align: name}
    pairs:
      - {reference: summer, query: winter}
  eynsham:
    kind: eynsham
    root: data/eynsham            # placeholder: set to your copy
    ground_truth: {type: positions, threshold_m: 40.0}
    pairs:
      - {reference: loop1, query: loop2}

webcams:
  sped:                           # SPED: AMOS cameras, February and August 2014
    kind: amos
    root: data/amos               # placeholder: set to your AMOS copy

curate:                           # the paper's SPED: Feb and Aug 2014, ~500 train + ~50 validation
  months: ["2014-02", "2014-08"]  # images per camera, resized to 256 x 256
  keep_undated: false
  min_images: 100
  val_count: 50
  max_train_per_camera: 500
  max_val_per_camera: 50
  size: 256

train:                            # the paper's schedule (Caffe's solver): 120k iterations of 50,
  iterations: 120000              # lr 0.01 divided by 10 every 60k, momentum 0.9, weight decay
  batch_size: 50                  # 0.005; the final weights (select: last)
  lr: 0.01
  lr_step: 60000
  gamma: 0.1
  momentum: 0.9
  weight_decay: 0.005
  val_every: 2000
  checkpoint_every: 2000
  select: last

models:                           # every network at the paper's 227 x 227 input, Caffe init
  caffenet:                       # ImageNet CaffeNet (downloaded: resources/weights/)
    {network: caffenet, input_size: 227, caffemodel: bvlc_reference_caffenet}
  placenet:                       # Places205-AlexNet (downloaded: resources/weights/)
    {network: placenet, input_size: 227, caffemodel: places205_alexnet}
  amosnet:                        # AMOSNet: from Caffe's fillers, trained on SPED
    {network: amosnet, input_size: 227, init: caffe, train_on: sped}
  hybridnet:                      # HybridNet: conv1-5 from the downloaded CaffeNet, trained on SPED
    network: hybridnet
    input_size: 227
    init: caffe
    init_from: caffenet
    init_layers: [conv1, conv2, conv3, conv4, conv5]
    train_on: sped
  amosnet_random:                 # the random-init controls: the same architectures and init,
    {network: amosnet, input_size: 227, init: caffe}          # untrained
  hybridnet_random: {network: hybridnet, input_size: 227, init: caffe, seed: 1}
  caffenet_random: {network: caffenet, input_size: 227, init: caffe, seed: 2}

cnn:                              # every model at every layer (conv3 ... fc8)
  layers: null
  metric: cosine
  feature_dtype: float32

encoders:                         # every encoder on every conv layer
  multiscale: {}
  holistic: {}
  crosslayer: {}

sequence:                         # SeqSLAM's search over each network's conv5 multiscale rows
  runs:
    - {model: amosnet, layer: conv5, encoder: multiscale}
    - {model: hybridnet, layer: conv5, encoder: multiscale}
    - {model: caffenet, layer: conv5, encoder: multiscale}
    - {model: placenet, layer: conv5, encoder: multiscale}

methods: [seqslam, seqslam_improved, sad, bow, bow_verified, cnn]

bow:
  vocabulary_size: 1000
  verify_top_k: 10

evaluation:
  recall_ks: [1, 5, 10]
  bootstrap: 1000
  bootstrap_seed: 0
  ci: 0.95
