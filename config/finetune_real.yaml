# Overlay: fine-tune the weather recipe's AMOSNet and HybridNet on the real webcams in
# ../shared/data/webcams, then evaluate them on Gardens Point (and the synthetic route) beside the
# networks they start from and the random-init controls. Use it after places_at_scale_weather:
#   .venv/bin/snakemake --cores 2 --configfile config/config.yaml \
#       config/places_at_scale_weather.yaml config/finetune_real.yaml
# Why (issue 14): the synthetic night (lit windows, street lamps) does not carry over to Gardens
# Point's campus at night; the issue allows fine-tuning on the real webcams after the synthetic
# archive, with the weights column saying so (here fractal-pretrain+trained:synthetic_amos+
# trained:real for HybridNet).
# The recipe was fixed before any Gardens Point number was read, and not tuned on it: every layer
# but fc8 from the synthetic model (fc8 is new: one output per real camera), 500 iterations of 25
# at lr 0.001 (a third of the synthetic schedule's, the usual fine-tuning step down), /10 at 400,
# the last pass kept (the real archive has no held-out cameras to select on).
# Measured (issue 14, Zen 5; 4 min over a finished places_at_scale_weather run): curation keeps 11
# of 207 cameras (370 train + 40 val images); both reach val top-1 1.0. Gardens Point conv5 auc:
#   day_right -> night_right  AMOSNet 0.126 (before 0.138, control 0.122), HybridNet 0.136
#                             (before 0.133, control 0.100)
#   day_left -> night_right   AMOSNet 0.045 (before 0.045), HybridNet 0.034 (before 0.032)
# So it does not help: eleven cameras, most without a night, do not teach a real night.
webcams:
  real:
    kind: amos
    root: ../shared/data/webcams      # one folder per camera, YYYYMMDD_HHMMSS.jpg
    curate: {months: [], min_images: 10, val_fraction: 0.1}   # 2012-2018: every month
datasets:
  gardens_point:
    kind: gardens_point
    root: ../shared/data/gardens_point
    ground_truth: {type: frame_aligned, tolerance: 2}   # +-2 frames (VPR-Bench)
    pairs:
      - {reference: day_left, query: night_right}       # the paper's pair
      - {reference: day_right, query: night_right}
      - {reference: day_left, query: day_right}
models:
  amosnet_real:
    network: amosnet
    input_size: 127
    init: kaiming
    input_norm: lcn_colour
    init_from: amosnet
    init_layers: [conv1, conv2, conv3, conv4, conv5, conv6, fc7]
    train_on: real
    train: &finetune
      iterations: 500
      lr: 0.001
      lr_step: 400
      val_every: 100
      checkpoint_every: 100
      select: last
      channels_last: true
  hybridnet_real:
    network: hybridnet
    input_size: 127
    init: kaiming
    input_norm: lcn_colour
    init_from: hybridnet
    init_layers: [conv1, conv2, conv3, conv4, conv5, conv6, fc7]
    train_on: real
    train: *finetune
