# vprscale default configuration: runs offline, on data the workflow generates itself.
# Every key is described in workflow/schemas/config.schema.yaml; config/README.md explains the knobs.
# Runtime settings (cores, memory, cluster) do not belong here: pass them on the command line.

datasets:
  synthetic:                      # a name of your choice; it appears in result paths and tables
    kind: synthetic_route         # generated offline into resources/datasets/synthetic/
    generate:                     # generator settings (vprscale.synthetic.routes.DEFAULT_ROUTE_CONF)
      seed: 0                     # same seed -> identical images
      n_frames: 150               # frames per traverse
      frame_spacing_m: 3.0        # metres travelled between frames
      image_size: [256, 192]      # width, height
      traverses:                  # name -> rendering condition and sideways camera shift
        day: {condition: day, lateral_offset_m: 0.0}            # the reference (first traverse)
        day_repeat: {condition: day, lateral_offset_m: 0.0}     # same conditions, other transients
        dusk: {condition: dusk, lateral_offset_m: 0.0}
        night: {condition: night, lateral_offset_m: 0.0}
        winter: {condition: winter, lateral_offset_m: 0.0}
        fog: {condition: fog, lateral_offset_m: 0.0}
        day_shifted: {condition: day, lateral_offset_m: 2.5}    # viewpoint change
    ground_truth:
      type: frame_aligned         # frame i is the same place in every traverse
      tolerance: 2                # +-2 frames count as a correct match (VPR-Bench convention)
      align: index                # pair frame i with frame i (equal frame counts are checked)
    # pairs: default = every traverse (query) against the first one (reference)

webcams:
  synthetic_amos:                 # AMOS-style archive for the curation and training stages
    kind: synthetic_webcams       # generated offline into resources/webcams/synthetic_amos/
    generate:                     # its scenes are other worlds than the route benchmark's: each
      seed: 0                     # camera's world comes from its own seed drawn from (seed, 2014,
      n_cameras: 16               # camera), never the route's world (test_deep checks it), as
      images_per_camera: 40       # SPED is geographically apart from the test datasets
      image_size: [256, 192]
      months: ["2014-02", "2014-08"]   # like SPED: February and August 2014
      black_fraction: 0.05        # pitch-black frames for curation to remove
      corrupt_fraction: 0.04      # truncated or garbage files for curation to remove
      holdout_cameras: 32         # held-out places (never a class): each trained model's
                                  # validation of invariance, per condition (history.csv)

fractals:                         # formula-driven pre-training data (FractalDB-style, offline)
  fractaldb:                      # -> resources/fractals/fractaldb/, the stand-in for ImageNet
    generate: {seed: 0, n_classes: 32, images_per_class: 40, val_per_class: 4, size: 256}

curate:                           # SPED-style curation of every webcam archive
  months: ["2014-02", "2014-08"]  # capture months kept (the paper's); [] = all
  min_images: 10                  # cameras with fewer usable images are dropped
  val_fraction: 0.1               # per camera (the paper: ~50 of ~550)
  size: 256                       # resized once to the training size (the paper's 256x256)

train:                            # shared by every model with train_on. The paper: 120k iterations
  iterations: 300                 # of batch 50, lr 0.01 / 10 every 60k, from Caffe's fillers. The
  batch_size: 25                  # offline budget (the whole default run within 15 minutes on 2
  lr: 0.003                       # cores) is 300 iterations of 25 on 127-pixel crops (the models'
  lr_step: 200                    # input_size) from init: kaiming, which learns in that time where
  gamma: 0.1                      # the paper's init stays at chance
  momentum: 0.9
  weight_decay: 0.005
  val_every: 100
  checkpoint_every: 100

models:                           # name -> architecture and where its weights come from; every
  # model has the lcn front end (local contrast normalisation of the grey image, chosen on the
  # held-out places: it alone lifts random-init conv5 from 0.14 to 1.00 R@1 on held-out dusk),
  # and each control its trained model's, so that trained-vs-control measures training alone
  fractal_caffenet:               # CaffeNet pre-trained on fractals: the offline CaffeNet row
    {network: caffenet, input_size: 127, init: kaiming, input_norm: lcn, train_on: fractaldb}
  amosnet:                        # AMOSNet: trained from scratch on the curated webcams
    network: amosnet
    input_size: 127
    init: kaiming
    input_norm: lcn
    train_on: synthetic_amos
    train: {select: places}       # model.pt: the pass (100, 200 or 300) best on held-out places
  hybridnet:                      # HybridNet: conv1-5 from the fractal CaffeNet, then trained
    network: hybridnet
    input_size: 127
    init: kaiming
    input_norm: lcn
    init_from: fractal_caffenet
    init_layers: [conv1, conv2, conv3, conv4, conv5]
    train_on: synthetic_amos
    train: {select: places}
  # controls: the initial weights, never trained. amosnet_random has amosnet's seed (so its
  # starting point); caffenet_random its own seed, since CaffeNet's conv1-5 are AMOSNet's shapes
  # and the same seed would give the same conv1-conv5 weights
  amosnet_random: {network: amosnet, input_size: 127, init: kaiming, input_norm: lcn}
  hybridnet_random: {network: hybridnet, input_size: 127, init: kaiming, input_norm: lcn, seed: 1}
  caffenet_random: {network: caffenet, input_size: 127, init: kaiming, input_norm: lcn, seed: 2}

cnn:                              # features of every model at every layer, "no encoding"
  layers: null                    # null = all: conv3..conv6, fc7, fc8 (fc6 for CaffeNet)
  metric: cosine                  # cosine | l2 | l1
  feature_dtype: float32          # float16 halves the cache

encoders:                         # conv maps -> one descriptor per image (vprscale.encoders);
  multiscale: {}                  # the paper's pyramid max pooling, S = 1..4, every conv layer
  holistic: {}                    # SPoC: sum pooling of the whole map, every conv layer
  crosslayer: {}                  # Liu et al.: conv5 local features pooled by conv6's channels
                                  # (conv4+conv5 on CaffeNet), PCA fitted on the reference only

sequence:                         # SeqSLAM's sequence search over a cnn row's similarity matrix
  runs:                           # (method cnn+seq): each trained network at conv5, multiscale,
    - {model: amosnet, layer: conv5, encoder: multiscale}          # chosen before any run from
    - {model: hybridnet, layer: conv5, encoder: multiscale}        # the paper (its best layer
    - {model: fractal_caffenet, layer: conv5, encoder: multiscale}  # and encoder), not tuned
    - {model: amosnet_random, layer: conv5, encoder: multiscale}    # the controls: what the
    - {model: hybridnet_random, layer: conv5, encoder: multiscale}  # sequence search gives alone

methods: [seqslam, seqslam_improved, sad, bow, bow_verified, cnn]   # run on every pair

bow:                              # SIFT bag-of-words (vprscale.baselines.bow.DEFAULT_BOW_CONF)
  vocabulary_size: 1000           # k-means on the reference traverse's RootSIFT descriptors
  verify_top_k: 10                # bow candidates re-ranked by RANSAC inliers (bow_verified)

seqslam:                          # OpenSeqSLAM defaults (Milford & Wyeth, ICRA 2012); seqslam is
                                  # OpenSeqSLAM exactly, seqslam_improved vprscale's variant
  image_size: [64, 32]            # width, height of the downsampled grey image
  patch_size: 8                   # patch normalisation side (pixels)
  enhance_window: 10              # local contrast enhancement window (reference frames)
  sequence_length: 10             # ds: query frames per sequence
  v_min: 0.8                      # trajectory velocities searched (reference frames per query frame)
  v_max: 1.2
  v_step: 0.1
  match_window: 10                # frames around the best match excluded for the second best

matching:
  mode: full                      # full similarity matrix (chunked), or topk (faiss retrieval)
  k: 100                          # references kept per query in topk mode
  chunk_size: 1024                # query rows per block (bounds memory)

evaluation:
  recall_ks: [1, 5, 10]           # Recall@K values
  bootstrap: 1000                 # resamples of the queries for the 95% intervals (0 = off)
  bootstrap_seed: 0
  ci: 0.95
