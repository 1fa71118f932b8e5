# Overlay: places_at_scale_colour.yaml (the paper's softmax over 256 cameras x 24 images, 6,000
# iterations of 25, front end lcn_colour for AMOSNet, HybridNet and their controls) on an archive
# whose weather teaches winter and fog: every camera in a snowy climate, every February daytime
# capture snowy, fog at 0.3 of the other daytime captures. Use it after the default config:
#   .venv/bin/snakemake --cores 2 --configfile config/config.yaml config/places_at_scale_weather.yaml
# Why (issue 14): the default archive has about 1.7 winter images per camera; AMOSNet learnt to
# classify them (0.85 val top-1) but not winter invariance (held-out places' winter AUC 0.56,
# its initial weights' 0.56). This weather has 1,101 winter and 439 fog images of 6,144 (default:
# 425 and 175), fewer day (944 against 1,838).
# Chosen on held-out routes (4 streets x 60 frames, never a test street;
# bench/bench_heldout_routes.py), conv5 AUC dusk / night / winter / fog, AMOSNet:
#   default weather                               0.883 / 0.222 / 0.024 / 0.231  (mean 0.340)
#   snowy_cameras 1, snow_probability 1           0.745 / 0.160 / 0.101 / 0.076  (mean 0.271)
#   this overlay (also fog_probability 0.3)       0.684 / 0.117 / 0.086 / 0.291  (mean 0.294)
#   the lcn_colour control (untrained)            0.219 / 0.009 / 0.047 / 0.004
# The rule: the recipe must beat its control on every held-out route condition (the issue's
# target, on validation), then the highest mean. The default weather fails winter; this overlay
# beats the control on all four and has the higher mean of the two that do.
# Test route, read once after the choice (AMOSNet, conv5 multiscale auc [95%], trained through
# vprscale.deep.train.train_model on this overlay's store with its train conf, Zen 5):
#   dusk 0.736 [0.652, 0.816], night 0.156 [0.097, 0.241], fog 0.350 [0.253, 0.446], each
#   disjoint from its control's (0.206 [0.128, 0.298], 0.003 [0.000, 0.013], 0.083 [0.045,
#   0.151]); winter 0.174 [0.113, 0.260], above the control's 0.136 [0.075, 0.213] but not
#   disjoint. Default weather: dusk 0.940, night 0.321, winter 0.047, fog 0.240.
# HybridNet (conv1-5 from the default fractal CaffeNet, trained the same way): dusk 0.674 [0.579,
#   0.763], night 0.091 [0.047, 0.151], winter 0.248 [0.170, 0.338], fog 0.290 [0.200, 0.386], all
#   four disjoint from its control's (0.153 [0.093, 0.240], 0.008 [0.002, 0.022], 0.058 [0.027,
#   0.107], 0.093 [0.049, 0.155]); its held-out routes 0.535 / 0.094 / 0.168 / 0.159 (control
#   0.129 / 0.004 / 0.036 / 0.108).
# The overlay end to end over a finished places_at_scale_colour run: 52 min (AMOSNet 24 min,
# HybridNet 22 min of training at about 100 images/s), the numbers above to the third decimal.
# cnn+seq: AMOSNet dusk 0.835, night 0.105, winter 0.092, fog 0.727; HybridNet 0.852 / 0.067 /
# 0.305 / 0.487 (seqslam_improved 1.0 / 0.866 / 0.965 / 1.0). With config/gardens_point.yaml's
# pairs, day_right -> night_right conv5: AMOSNet 0.138 [0.086, 0.197] (control 0.122), HybridNet
# 0.133 [0.080, 0.202] (control 0.100); cnn+seq over HybridNet 0.360 [0.274, 0.449] against
# seqslam_improved's 0.190 [0.130, 0.260], but cnn+seq over the untrained controls gets 0.255
# (HybridNet's) and 0.334 (AMOSNet's): the sequence search over lcn_colour features, not training.
webcams:
  synthetic_amos:
    generate:
      n_cameras: 256
      images_per_camera: 24
      snowy_cameras: 1.0
      snow_probability: 1.0
      fog_probability: 0.3
models:
  amosnet:
    input_norm: lcn_colour
    train: {iterations: 6000, lr_step: 4800, val_every: 1000, checkpoint_every: 1000, channels_last: true}
  hybridnet:
    input_norm: lcn_colour
    train: {iterations: 6000, lr_step: 4800, val_every: 1000, checkpoint_every: 1000, channels_last: true}
  amosnet_random: {input_norm: lcn_colour}
  hybridnet_random: {input_norm: lcn_colour}
