# Overlay: the paper's recipe (softmax over cameras, SGD, the default front end) with more places
# and the iterations it takes to leave chance with them. Use it after the default config:
#   .venv/bin/snakemake --cores 2 --configfile config/config.yaml config/places_at_scale.yaml
# 256 cameras x 24 images (each its own world, as the default archive's 16), and 6,000 iterations
# of 25 for AMOSNet and HybridNet (lr step at 4,800; the pass best on the held-out places kept).
# Measured (issue 14, Zen 5): at 256 classes softmax stays at chance (loss ln 256) for ~2,000
# iterations; by 4,000 it tells the 32 held-out places apart at night (conv5 R@1 0.91 against
# its initial weights' 0.34) and AMOSNet's route night is 0.076 [0.034, 0.131] against its
# control's 0.016 [0.005, 0.038]. About 15 min of training per model on this 2-core machine.
webcams:
  synthetic_amos:
    generate: {n_cameras: 256, images_per_camera: 24}
models:
  amosnet:
    train: {iterations: 6000, lr_step: 4800, val_every: 1000, checkpoint_every: 1000}
  hybridnet:
    train: {iterations: 6000, lr_step: 4800, val_every: 1000, checkpoint_every: 1000}
