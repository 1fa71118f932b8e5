# Overlay: places_at_scale.yaml's recipe (the paper's softmax over 256 cameras x 24 images, 6,000
# iterations of 25) with the front end lcn_colour for AMOSNet, HybridNet and their controls: the
# grey of lcn as CIELAB's L*, with the image's own colours. Use it after the default config:
#   .venv/bin/snakemake --cores 2 --configfile config/config.yaml config/places_at_scale_colour.yaml
# Why: lcn (grey) keeps softmax at chance for ~2,000 iterations over 256 classes; with the colours
# kept it leaves chance about twice as soon (val top-1 0.37 at 2,000, 0.98 at 6,000).
# Measured (issue 14, Zen 5): the overlay end to end over a finished places_at_scale run took
# 43 min (AMOSNet and HybridNet, 6,000 iterations each at about 130 images/s; their extraction,
# encoding, matching and evaluation; the archive and curated store were reused). Test route, read
# once, conv5 multiscale auc [95%] (trained / its lcn_colour control):
#   AMOSNet   dusk 0.940 [0.897, 0.978] / 0.206; night 0.321 [0.228, 0.423] / 0.003 [0.000, 0.013];
#             winter 0.047 / 0.136; fog 0.240 [0.163, 0.332] / 0.083 [0.045, 0.151]
#   HybridNet dusk 0.911 [0.856, 0.967] / 0.153; night 0.231 [0.157, 0.324] / 0.008 [0.002, 0.022];
#             winter 0.046 / 0.058; fog 0.187 [0.123, 0.273] / 0.093 [0.049, 0.155] (conv6: 0.281
#             [0.200, 0.377] / 0.048)
#   cnn+seq over AMOSNet: night 0.332, fog 0.832, dusk 0.877 (seqslam_improved 0.866, 1.0, 1.0).
# Held-out routes (4 streets x 60 frames, validation only; bench/bench_heldout_routes.py), conv5
# AUC dusk / night / winter / fog: AMOSNet 0.883 / 0.222 / 0.024 / 0.231, HybridNet 0.814 / 0.151
# / 0.025 / 0.060, their controls 0.219 / 0.009 / 0.047 / 0.004 and 0.129 / 0.004 / 0.036 / 0.108.
# The fractal CaffeNet (HybridNet's conv1-5) and caffenet_random keep lcn.
# Winter is what this weather does not teach: about 1.7 winter images per camera. With every
# February daytime capture snowy (generate: {snowy_cameras: 1.0, snow_probability: 1.0}, 18% of
# the images winter) AMOSNet's held-out places' winter rose from 0.56 to 0.75 AUC and its held-out
# routes' winter from 0.024 to 0.101 (control 0.047), while route dusk, night and fog fell (0.745,
# 0.160, 0.076). With {snowy_cameras: 1.0, fog_probability: 0.3}: test winter 0.097, fog 0.436.
webcams:
  synthetic_amos:
    generate: {n_cameras: 256, images_per_camera: 24}
models:
  amosnet:
    input_norm: lcn_colour
    train: {iterations: 6000, lr_step: 4800, val_every: 1000, checkpoint_every: 1000, channels_last: true}
  hybridnet:
    input_norm: lcn_colour
    train: {iterations: 6000, lr_step: 4800, val_every: 1000, checkpoint_every: 1000, channels_last: true}
  amosnet_random: {input_norm: lcn_colour}
  hybridnet_random: {input_norm: lcn_colour}
