# A single-GPU workstation: `snakemake --profile profiles/workstation --configfile config/paper.yaml`
# (README, "The full reproduction on a GPU or a cluster"). The workflow profile
# (workflow/profiles/default: force-use-threads) still applies. Edit the numbers to your machine.
cores: all
# What the scheduler may hand out at once: one job with `gpu=1` at a time (train_model, the only
# stage on CUDA), and the jobs' summed mem_mb estimates (vprscale.resources) below the RAM you
# give the run (here 56 GB of a 64 GB machine).
resources:
  - gpu=1
  - mem_mb=56000
# train_model's data-loader processes are its threads - 1 (decoding 256 x 256 JPEGs for the GPU;
# one is too few for 120k iterations of 50). Results do not depend on the worker count.
set-threads:
  - train_model=8
keep-going: true
rerun-incomplete: true
printshellcmds: true
