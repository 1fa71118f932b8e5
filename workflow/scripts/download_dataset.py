"""Rule download_dataset: vprscale.datasets.download.download_dataset."""

from vprscale.datasets.download import download_dataset
from vprscale.log import run_rule

run_rule(snakemake, download_dataset)  # noqa: F821
