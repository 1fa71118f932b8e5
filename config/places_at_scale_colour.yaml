# Overlay: places_at_scale.yaml's recipe (the paper's softmax over 256 cameras x 24 images, 6,000
# iterations of 25) with the front end lcn_colour for AMOSNet, HybridNet and their controls: the
# grey of lcn as CIELAB's L*, with the image's own colours. Use it after the default config:
#   .venv/bin/snakemake --cores 2 --configfile config/config.yaml config/places_at_scale_colour.yaml
# Why: lcn (grey) keeps softmax at chance for ~2,000 iterations over 256 classes; with the colours
# kept it leaves chance about twice as soon (val top-1 0.37 at 2,000, 0.98 at 6,000).
# Measured (issue 14, Zen 5), AMOSNet through vprscale.deep.train.train_model on this overlay's
# store with this train conf (the overlay end to end, and HybridNet, not yet run):
# - held-out routes (4 streets x 60 frames, validation only), conv5 AUC: dusk 0.883, night 0.222,
#   winter 0.024, fog 0.231, against its lcn_colour control's 0.219, 0.009, 0.047, 0.004 and the
#   default lcn control's 0.448, 0.013, 0.201, 0.156;
# - the test route, read once (conv5 multiscale auc [95%]): dusk 0.940 [0.897, 0.978], night
#   0.321 [0.228, 0.423], fog 0.240 [0.163, 0.332], all disjoint from its control's (0.206,
#   0.003, 0.083 [0.045, 0.151]); winter 0.047 [0.024, 0.089] below it (0.136).
# The fractal CaffeNet (HybridNet's conv1-5) and caffenet_random keep lcn.
# With generate: {snowy_cameras: 1.0, fog_probability: 0.3}: test winter 0.097, fog 0.436, dusk 0.824,
# night 0.215; held-out routes prefer the default weather (mean conv5 AUC 0.340 against 0.314).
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
