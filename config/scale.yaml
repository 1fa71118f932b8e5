# vprscale scale configuration (issue 14): features learnt at scale, offline.
#
#   .venv/bin/snakemake --cores all --configfile config/scale.yaml
#
# A SPED-scale synthetic archive (2,543 fixed cameras, as the paper's SPED, plus 128 held-out
# places), curated; the fractal CaffeNet pre-trained; AMOSNet (from scratch) and HybridNet
# (conv1-5 from the fractal CaffeNet) trained with the paper's loss (softmax over places) and
# schedule shape (SGD, momentum 0.9, weight decay 0.005, step decay), each beside its random-init
# control; the scaling study (the same recipe on 16 ... 1024 cameras at one budget); evaluated on
# the synthetic route benchmark, Gardens Point and Nordland 64x32 (from ../shared/data, see its
# README). Kill it and rerun: every finished output is kept and training resumes from its last
# checkpoint. Longer schedules are the same config with more iterations (train.iterations, the
# models' train: entries), trained again from the start (a finished run keeps no checkpoint).
#
# Cost on a 2-core CPU (the budget: about 90 minutes): rendering ~16k images, curation, about
# 6,000 SGD iterations of 25 at 127 px in all, then the evaluation; measured: 77 min 42 s for its
# 627 jobs on a 2-core AMD EPYC (Zen 3), 30 min 44 s on a Zen 5 (AVX-512), 9.8 GB under results/.
# On a GPU, the paper's schedule is train: {iterations: 120000, batch_size: 50, lr: 0.01,
# lr_step: 60000} with the models' input_size: 227 (see README, "Several GPUs").

datasets:
  synthetic:                      # the offline route benchmark, as in config.yaml
    kind: synthetic_route
    generate:
      seed: 0
      n_frames: 150
      frame_spacing_m: 3.0
      image_size: [256, 192]
      traverses:
        day: {condition: day, lateral_offset_m: 0.0}       # the four appearance changes of the
        dusk: {condition: dusk, lateral_offset_m: 0.0}     # targets (config.yaml has day_repeat
        night: {condition: night, lateral_offset_m: 0.0}   # and day_shifted too)
        winter: {condition: winter, lateral_offset_m: 0.0}
        fog: {condition: fog, lateral_offset_m: 0.0}
    ground_truth: {type: frame_aligned, tolerance: 2, align: index}
  gardens_point:                  # real day/night + viewpoint (../shared/data/gardens_point)
    kind: gardens_point
    root: ../shared/data/gardens_point
    ground_truth: {type: frame_aligned, tolerance: 2}
    pairs:
      - {reference: day_left, query: night_right}
      - {reference: day_right, query: night_right}
      - {reference: day_left, query: day_right}
  nordland_64x32_upsampled:       # the 64x32 thumbnails, upsampled to each network's input:
    kind: nordland                # the name says so in every table
    root: ../shared/data/nordland_64x32
    ground_truth: {type: frame_aligned, tolerance: 2}
    pairs:
      - {reference: summer, query: winter}

webcams:
  synthetic_sped:                 # SPED's size in cameras; few images each (the study's finding:
    kind: synthetic_webcams       # many places with few images each, rather than the reverse)
    generate:
      seed: 0
      n_cameras: 2543
      images_per_camera: 6
      image_size: [256, 192]
      months: ["2014-02", "2014-08"]
      black_fraction: 0.02
      corrupt_fraction: 0.02
      holdout_cameras: 128
      holdout_route_frames: 60    # a held-out route scored like the benchmark (route_<condition>
                                  # in history.csv): held-out places overstate what training buys

fractals:
  fractaldb:
    generate: {seed: 0, n_classes: 64, images_per_class: 40, val_per_class: 4, size: 256}

curate:
  months: ["2014-02", "2014-08"]
  min_images: 4
  val_fraction: 0.1
  size: 137                       # the 127-px crop's resize (Caffe's 227/256): decoded once, small

train:                            # the paper's loss and schedule shape at the offline budget
  iterations: 1500
  batch_size: 25
  lr: 0.003
  lr_step: 1000
  gamma: 0.1
  momentum: 0.9
  weight_decay: 0.005
  val_every: 250
  checkpoint_every: 250

models:
  fractal_caffenet:
    network: caffenet
    input_size: 127
    init: kaiming
    input_norm: lcn
    train_on: fractaldb
    train: {iterations: 600, lr_step: 400, val_every: 200, checkpoint_every: 200}
  amosnet: {network: amosnet, input_size: 127, init: kaiming, input_norm: lcn, train_on: synthetic_sped}
  hybridnet:
    network: hybridnet
    input_size: 127
    init: kaiming
    input_norm: lcn
    init_from: fractal_caffenet
    init_layers: [conv1, conv2, conv3, conv4, conv5]
    train_on: synthetic_sped
  amosnet_supcon:                 # not the paper's: AMOSNet trained with train.loss supcon (a
    network: amosnet              # supervised contrastive loss over conv5 place descriptors,
    input_size: 127               # vprscale.deep.train.losses) on the same archive; its own name
    init: kaiming                 # and weights label (trained-supcon:...), beside AMOSNet's rows;
    input_norm: lcn               # same seed, so amosnet_random is its control too
    train_on: synthetic_sped
    train: {loss: supcon, batch_size: 24, weight_decay: 0.0005, select: places}
  amosnet_random: {network: amosnet, input_size: 127, init: kaiming, input_norm: lcn}
  hybridnet_random: {network: hybridnet, input_size: 127, init: kaiming, input_norm: lcn, seed: 1}
  caffenet_random: {network: caffenet, input_size: 127, init: kaiming, input_norm: lcn, seed: 2}

scaling:                          # held-out and test invariance against training cameras
  model: amosnet
  cameras: [16, 64, 256, 1024]
  train: {iterations: 400, lr_step: 300, val_every: 200, checkpoint_every: 200}
  rows: [{layer: conv5, encoder: multiscale}]

cnn:                              # the trained networks and their controls (the scaling models
  models: [amosnet, amosnet_random, hybridnet, hybridnet_random, amosnet_supcon]   # (the
                                  # scaling models are added at their rows)
  layers: null
  metric: cosine
  feature_dtype: float16          # Nordland's 3,576 frames x 6 layers x 9 models

encoders:
  multiscale: {}

sequence:
  runs:
    - {model: amosnet, layer: conv5, encoder: multiscale}
    - {model: hybridnet, layer: conv5, encoder: multiscale}

methods: [seqslam, seqslam_improved, sad, bow, bow_verified, cnn]

bow:
  vocabulary_size: 1000
  verify_top_k: 10

evaluation:
  recall_ks: [1, 5, 10]
  bootstrap: 1000
  bootstrap_seed: 0
  ci: 0.95
