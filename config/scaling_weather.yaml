# Overlay: the scaling study (issue 14, the paper's claim) with the weather recipe of
# places_at_scale_weather.yaml: AMOSNet's own recipe (softmax over places, 6,000 iterations of 25,
# lcn_colour, select: places) retrained on 16 and 64 of the archive's 256 cameras, and on all 256
# (amosnet_call), each beside the held-out places' iteration-0 value (its initial weights, the
# control). Use it after places_at_scale_weather.yaml:
#   .venv/bin/snakemake --cores 2 --configfile config/config.yaml \
#       config/places_at_scale_weather.yaml config/scaling_weather.yaml
# -> results/tables/scaling.csv/.md, results/figures/scaling.png, and the cnn rows of
# amosnet_c16, amosnet_c64 and amosnet_call (conv5 multiscale) on every pair of auc.csv.
# The budget is fixed at the recipe's own (scaling.train is empty): at the default's 300 or
# config/scale.yaml's 400 iterations a 256-camera softmax is still at chance (README, "The
# scaling study"). Cost over a finished places_at_scale_weather run: three trainings of 6,000
# iterations, the three points' evaluation.
scaling:
  model: amosnet
  cameras: [16, 64]
  train: {}
  rows: [{layer: conv5, encoder: multiscale}]
