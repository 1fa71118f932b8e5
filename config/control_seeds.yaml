# Overlay: each random-init control with five seeds, so that the reader tables and figures show
# what an untrained network gets by chance (median, min-max), and a trained row is marked only
# where its interval clears every seed. Use it beside any config, e.g.
#   .venv/bin/snakemake --cores 2 --configfile config/config.yaml config/control_seeds.yaml
# The first seed of each list is the control's own (the rows the base config already made are
# reused as they are); the others are new models <control>_seed<s>. AMOSNet and HybridNet share
# an architecture, and CaffeNet's conv1-5 are theirs, so the lists never share a seed (one seed
# would give the same initial weights).
models:
  amosnet_random: {seeds: [0, 3, 4, 5, 6]}
  hybridnet_random: {seeds: [1, 7, 8, 9, 10]}
  caffenet_random: {seeds: [2, 11, 12, 13, 14]}
