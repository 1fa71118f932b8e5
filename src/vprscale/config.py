"""Config validation: JSON schema (with defaults filled in) plus checks the schema cannot express.

Every error names the config key and what was expected, and is raised before any job runs.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import jsonschema
import yaml

from vprscale.datasets import dataset_pairs, dataset_spec, traverse_specs
from vprscale.datasets.loader import ground_truth_conf

DEFAULT_SCHEMA = Path(__file__).resolve().parents[2] / "workflow" / "schemas" / "config.schema.yaml"


class ConfigError(ValueError):
    """The configuration is invalid; the message names the key."""


def _with_defaults(validator_class):
    validate_properties = validator_class.VALIDATORS["properties"]

    def set_defaults(validator, properties, instance, schema):
        if isinstance(instance, dict):
            for key, sub in properties.items():
                if "default" in sub and key not in instance:
                    instance[key] = copy.deepcopy(sub["default"])
        yield from validate_properties(validator, properties, instance, schema)

    return jsonschema.validators.extend(validator_class, {"properties": set_defaults})


_Validator = _with_defaults(jsonschema.Draft7Validator)


def _key(path) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "<top level>"


def _format(error: jsonschema.ValidationError) -> str:
    key = _key(error.absolute_path)
    if error.validator == "additionalProperties":
        allowed = sorted(error.schema.get("properties", {}))
        extra = sorted(set(error.instance) - set(allowed))
        hint = f" (allowed: {', '.join(allowed)})" if allowed else ""
        return f"config key {key!r}: unknown key(s) {', '.join(map(repr, extra))}{hint}"
    if error.validator == "required":
        return f"config key {key!r}: {error.message}"
    if error.validator == "enum":
        return (
            f"config key {key!r}: {error.instance!r} is not one of "
            f"{', '.join(map(str, error.validator_value))}"
        )
    return f"config key {key!r}: {error.message}"


def _retype(current: Any, as_strings: Any, typed: Any) -> Any:
    """``typed`` where ``current`` is what Snakemake made of an override (``as_strings``)."""
    if current == as_strings:
        return typed
    if isinstance(current, dict) and isinstance(as_strings, dict) and isinstance(typed, dict):
        out = dict(current)
        for key, value in typed.items():
            if key in current and key in as_strings:
                out[key] = _retype(current[key], as_strings[key], value)
        return out
    return current


def reparse_config_overrides(config: dict[str, Any], config_args: list[str] | None) -> None:
    """Give ``--config key=VALUE`` overrides their YAML types, in place.

    Snakemake reads a nested ``--config`` value with YAML's BaseLoader, so
    ``--config seqslam='{sequence_length: 20}'`` arrives as ``{'sequence_length': '20'}`` and the
    schema refuses the string. Each override is parsed again with ``yaml.safe_load`` and put in
    place of the values that came from it (a value the config file set and the override did not
    touch is left alone). Scalars need nothing: Snakemake already tries int, float and bool.
    """
    for entry in config_args or []:
        key, sep, value = str(entry).partition("=")
        if not sep or key not in config:
            continue
        try:
            as_strings = yaml.load(value, Loader=yaml.BaseLoader)
            typed = yaml.safe_load(value)
        except yaml.YAMLError:
            continue
        if isinstance(as_strings, dict | list):
            config[key] = _retype(config[key], as_strings, typed)


def load_schema(path: str | Path = DEFAULT_SCHEMA) -> dict:
    with open(path) as fh:
        return yaml.safe_load(fh)


def validate_config(config: dict[str, Any], schema: str | Path | dict = DEFAULT_SCHEMA) -> dict:
    """Validate ``config`` in place, filling defaults; raise :class:`ConfigError` on any problem."""
    schema = schema if isinstance(schema, dict) else load_schema(schema)
    errors = sorted(_Validator(schema).iter_errors(config), key=lambda e: list(e.absolute_path))
    if errors:
        lines = [_format(e) for e in errors]
        raise ConfigError("invalid config:\n  " + "\n  ".join(lines))
    from vprscale.baselines.seqslam import merge_conf

    _check_generator("seqslam", config["seqslam"], merge_conf)
    _check_local_roots(config)
    for name, dconf in config["datasets"].items():
        _check_dataset(name, dconf)
    for name, wconf in config.get("webcams", {}).items():
        _check_webcams(name, wconf)
    return config


def _check_generator(key: str, conf: dict, merge) -> None:
    try:
        merge(conf)
    except ValueError as err:
        raise ConfigError(f"config key {key!r}: {err}") from None


def _missing_root(key: str, root: str, what: str) -> str:
    return f"config key {key}.root: folder {root!r} does not exist (expected {what})"


def _check_local_roots(config: dict[str, Any]) -> None:
    """Every ``root:`` of the config that is not a folder, all named at once: a config such as
    config/paper.yaml, whose local copies (AMOS, Nordland, Eynsham) are placeholders until
    set, then says in one message each key to set and what it should hold."""
    from vprscale.datasets.registry import WEBCAM_ARCHIVES

    missing = []
    for name, dconf in config["datasets"].items():
        root = dconf.get("root")
        if root and not Path(root).is_dir():
            spec = dataset_spec(dconf["kind"])
            what = f"a local copy of the {spec.kind} dataset" + (
                f": {spec.manual}" if spec.manual else ""
            )
            missing.append(_missing_root(f"datasets.{name}", root, what))
    for name, wconf in config.get("webcams", {}).items():
        root = wconf.get("root")
        if root and not Path(root).is_dir():
            archive = WEBCAM_ARCHIVES.get(wconf["kind"], {})
            layout = archive.get("layout", "one folder per camera")
            what = f"a webcam archive of kind {wconf['kind']}: {layout}"
            if archive.get("manual"):
                what += f"; {archive['manual']}"
            missing.append(_missing_root(f"webcams.{name}", root, what))
    if len(missing) == 1:
        raise ConfigError(missing[0])
    if missing:
        raise ConfigError(
            f"{len(missing)} local folders are missing; set each key to your copy (in the config "
            "file or with --config):\n  " + "\n  ".join(missing)
        )


def _check_dataset(name: str, dconf: dict) -> None:
    key = f"datasets.{name}"
    spec = dataset_spec(dconf["kind"])
    root = dconf.get("root")
    if "generate" in dconf and spec.kind != "synthetic_route":
        raise ConfigError(f"config key {key}.generate: only kind synthetic_route is generated")
    if spec.kind == "synthetic_route":
        from vprscale.synthetic.routes import resolve_route_conf

        _check_generator(f"{key}.generate", dconf.get("generate", {}), resolve_route_conf)
    if spec.kind == "folder":
        for field in ("traverses", "ground_truth", "pairs"):
            if field not in dconf:
                raise ConfigError(f"config key {key}.{field} is required for kind 'folder'")
        if not root:
            raise ConfigError(f"config key {key}.root is required for kind 'folder'")
    # a root that is no folder was named by _check_local_roots, with every other one
    if not root and spec.kind not in ("synthetic_route",) and not spec.downloads:
        raise ConfigError(
            f"config key {key}.root is required: {spec.kind} has no public download; get "
            f"{spec.manual or 'the dataset'} by hand and set {key}.root to its folder"
        )
    traverses = traverse_specs(dconf)
    pairs = dataset_pairs(dconf)
    if not pairs:
        raise ConfigError(f"config key {key}.pairs: no (reference, query) pairs to evaluate")
    for i, (ref, query) in enumerate(pairs):
        for field, trav in (("reference", ref), ("query", query)):
            if trav not in traverses:
                raise ConfigError(
                    f"config key {key}.pairs[{i}].{field}: unknown traverse {trav!r}; "
                    f"expected one of {', '.join(traverses)}"
                )
        if ref == query:
            raise ConfigError(f"config key {key}.pairs[{i}]: reference and query are both {ref!r}")
    gt = ground_truth_conf(dconf)
    needed = {"frame_aligned": "tolerance", "positions": "threshold_m", "correspondence": "file"}
    kind = gt.get("type")
    if kind not in needed:
        raise ConfigError(
            f"config key {key}.ground_truth.type: expected one of {', '.join(needed)}"
        )
    if needed[kind] not in gt:
        raise ConfigError(
            f"config key {key}.ground_truth.{needed[kind]} is required for type {kind}"
        )
    if "align" in gt and kind != "frame_aligned":
        raise ConfigError(
            f"config key {key}.ground_truth.align applies to type frame_aligned only, not {kind}"
        )
    if kind == "positions":
        for trav in {t for pair in pairs for t in pair}:
            if traverses[trav].positions is None:
                raise ConfigError(
                    f"config key {key}.traverses.{trav}.positions is required for ground truth "
                    f"from positions"
                )


def _check_webcams(name: str, wconf: dict) -> None:
    key = f"webcams.{name}"
    root = wconf.get("root")
    if wconf["kind"] == "synthetic_webcams":
        from vprscale.synthetic.webcams import resolve_webcam_conf

        _check_generator(f"{key}.generate", wconf.get("generate", {}), resolve_webcam_conf)
    elif not root:
        raise ConfigError(f"config key {key}.root is required for kind 'amos' (a local folder)")
