# SLURM (snakemake-executor-plugin-slurm, pinned in environment.txt): run on a login node, e.g.
# in tmux, from the repository root on storage the compute nodes share:
#   snakemake --profile profiles/slurm --configfile config/paper.yaml
# Each job becomes one sbatch job with the rule's threads (--cpus-per-task), its mem_mb
# estimate (vprscale.resources; --mem), the runtime below (--time) and, for train_model, the
# rule's gpu=1 (--gpus=1). Set the partitions (and slurm_account if your site needs one) to
# yours. README, "The full reproduction on a GPU or a cluster", has what each stage needs.
executor: slurm
jobs: 100                         # jobs queued at once
latency-wait: 60                  # seconds for a node's output to appear on shared storage
retries: 1                        # a job killed by the node (preemption, node failure) reruns once
keep-going: true
rerun-incomplete: true
default-resources:                # every job, unless its rule or set-resources says otherwise
  slurm_partition: "cpu"          # your CPU partition
  # slurm_account: "myproject"    # your account, where the site asks for one
  runtime: 60                     # minutes
  mem_mb: 4000                    # rules without an estimate of their own (small stages)
set-threads:
  train_model: 8                  # the GPU job: 7 data-loader processes feeding it
set-resources:
  train_model:                    # 120k iterations of 50 at 227: about 1-4 h on a current GPU
    slurm_partition: "gpu"        # your GPU partition (the rule's gpu=1 gives --gpus=1; to
    runtime: 1440                 # name a model, add gpu_model: "a100" -> --gpus=a100:1)
  extract_features:               # CPU, 2 threads: ~40 images/s at 227 (9,578 Eynsham frames)
    runtime: 240
  match_cnn_amosnet_hybridnet:    # every row of a model on one pair
    runtime: 180
  match_cnn_caffenet_placenet:
    runtime: 180
  verify_bow:                     # RANSAC on each query's top-10 candidates
    runtime: 240
