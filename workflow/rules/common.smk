# What every rule file shares: the config resolved once into a plan (vprscale.plan), the wildcard
# constraints built from it, and the one way a rule hands its stage its conf. Each rule file holds
# its own input functions and *_all target; report.smk holds the --report guard.
import inspect
import re
import sys
from pathlib import Path

from snakemake.exceptions import WorkflowError
from snakemake.utils import min_version

min_version("8.0")

try:
    from vprscale.config import ConfigError, reparse_config_overrides
    from vprscale.deep.models import WEIGHT_FILES
    from vprscale.log import run_stage
    from vprscale.plan import resolve
    from vprscale.resources import JobResources
except ImportError:
    raise WorkflowError(
        f"the vprscale package is not installed in this Python ({sys.executable}): run `make venv` "
        "and use .venv/bin/snakemake, or `pip install -r environment.txt && pip install --no-deps "
        "-e .` in your own environment"
    ) from None

# --config values arrive as strings from Snakemake's parser: give them their YAML types, then
# resolve the plan (schema, semantics, every local input checked), all before the first job.
reparse_config_overrides(config, workflow.config_settings.config_args)
try:
    PLAN = resolve(config, Path(workflow.basedir) / "schemas" / "config.schema.yaml")
except ConfigError as err:
    raise WorkflowError(str(err)) from None

RESOURCES = JobResources(PLAN)

NEVER = "(?!x)x"  # a regex that matches nothing


def alternatives(names):
    """A wildcard constraint that matches exactly ``names`` (and nothing when there are none)."""
    names = sorted(set(names))
    return "|".join(re.escape(n) for n in names) if names else NEVER


def stage_conf(rule, **fixed):
    """``params: conf=`` of a rule: ``PLAN.<rule>(...)`` called with the wildcards (and ``fixed``
    values) that it takes. It is exactly what the rule's stage reads besides its files, so a
    changed value reruns exactly the jobs that read it."""
    method = getattr(PLAN, rule)
    takes = inspect.signature(method).parameters

    def conf(wildcards):
        values = {**dict(wildcards.items()), **fixed}
        return method(**{k: v for k, v in values.items() if k in takes})

    return conf


def job_mem_mb(rule, **fixed):
    """``resources: mem_mb=`` of a heavy rule: ``RESOURCES.<rule>(...)`` (vprscale.resources)
    called with the wildcards, ``fixed`` values and threads that it takes, an estimate of the
    job's peak memory from the plan (frame counts, networks, batch sizes). Snakemake schedules
    by it (a profile's --resources, a cluster's memory request); it changes nothing computed.
    """
    method = getattr(RESOURCES, rule)
    takes = inspect.signature(method).parameters

    def mem_mb(wildcards, threads):
        values = {**dict(wildcards.items()), **fixed, "threads": threads}
        return method(**{k: v for k, v in values.items() if k in takes})

    return mem_mb


wildcard_constraints:
    dataset=alternatives(PLAN.datasets),
    traverse=alternatives(PLAN.traverse_names()),
    reference=alternatives(ref for _, ref, _ in PLAN.pairs),
    query=alternatives(query for _, _, query in PLAN.pairs),
    method=alternatives(PLAN.pixel_methods),
    archive=alternatives(PLAN.webcams),
    fractal=alternatives(PLAN.fractals),
    model=alternatives(PLAN.models),
    layer=alternatives(label for rows in PLAN.model_rows.values() for label, _ in rows),
    encoder=alternatives(PLAN.encoder_names),
    weightfile=alternatives(WEIGHT_FILES),


onstart:
    if not workflow.use_threads:
        logger.warning(
            "vprscale: running without force-use-threads (the workflow profile "
            "workflow/profiles/default sets it): each run: job starts a Snakemake of its own, "
            "which is slow (the results are the same)"
        )
