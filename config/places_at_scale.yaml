# Overlay: the paper's recipe (softmax over cameras, SGD, the default front end) with more places
# and the iterations it takes to leave chance with them. Use it after the default config:
#   .venv/bin/snakemake --cores 2 --configfile config/config.yaml config/places_at_scale.yaml
# 256 cameras x 24 images (each its own world, as the default archive's 16), and 6,000 iterations
# of 25 for AMOSNet and HybridNet (lr step at 4,800; the pass best on the held-out places kept).
# Measured (issue 14, Zen 5): at 256 classes softmax stays at chance (loss ln 256) for ~2,000
# iterations; by 4,000 it tells the 32 held-out places apart at night (conv5 R@1 0.91 against
# its initial weights' 0.34). On the route (conv5 multiscale), night: AMOSNet 0.076 [0.034, 0.131]
# against its control's 0.016, HybridNet 0.053 [0.024, 0.105] against 0.007 (both marked above
# their controls), dusk 0.594 and 0.637 against 0.501 and 0.329; winter level, fog below. The
# overlay took 32 min over a finished default run (about 15 min of training per model, 2 cores).
# Winter and fog are rare in the default weather (5% and 3% of the images). With
# generate: {snowy_cameras: 1.0, fog_probability: 0.3} AMOSNet's route winter rose to 0.274
# [0.190, 0.362] (control 0.239) and fog to 0.111, night 0.071, dusk fell to 0.472. Its held-out
# places scored the same as this overlay's (mean conv5 AUC 0.90), so the weather stays the default.
webcams:
  synthetic_amos:
    generate: {n_cameras: 256, images_per_camera: 24}
models:
  amosnet:
    train: {iterations: 6000, lr_step: 4800, val_every: 1000, checkpoint_every: 1000}
  hybridnet:
    train: {iterations: 6000, lr_step: 4800, val_every: 1000, checkpoint_every: 1000}
