"""Shared figure styling: one colour per network, one line style per baseline, and the labels that
tell rows apart (which weights a bar or curve shows), so every figure reads the same way; and the
few helpers the figure and reader-table modules share for reading a dataset table's cells."""

from __future__ import annotations

import math

# one colour per network, the same in every figure (matplotlib's tab10 order)
NETWORK_COLOURS = {
    "amosnet": "#1f77b4",
    "hybridnet": "#ff7f0e",
    "caffenet": "#2ca02c",
    "placenet": "#d62728",
}
_SPARE = ("#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")

# baselines drawn as reference lines: (colour, line style)
BASELINE_STYLES = {
    "seqslam": ("#333333", "--"),
    "seqslam_improved": ("#333333", "-"),
    "sad": ("#8c564b", ":"),
    "bow": ("#9467bd", "-."),
    "bow_verified": ("#9467bd", "--"),
}

# the weights of a control: drawn faint beside its trained model
CONTROL_WEIGHTS = "random-init"
CONTROL_ALPHA = 0.35


def network_colour(network: str) -> str:
    """The network's colour; networks without one get a spare colour, fixed by their name."""
    if network in NETWORK_COLOURS:
        return NETWORK_COLOURS[network]
    return _SPARE[sum(network.encode()) % len(_SPARE)]


def baseline_style(method: str) -> tuple[str, str]:
    return BASELINE_STYLES.get(method, ("#555555", (0, (1, 2))))


def short_weights(label: str) -> str:
    """A weights label short enough for a legend: fractal-pretrain+trained:x -> fractal+tr:x."""
    for long, short in (("fractal-pretrain", "fractal"), ("trained:", "tr:"), ("-init", "")):
        label = label.replace(long, short)
    return label


def is_control(weights: str) -> bool:
    return weights == CONTROL_WEIGHTS


def number(value) -> float:
    """A dataset table's cell as a float: NaN when blank or absent."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def metric_cell(row: dict, metric: str) -> tuple[float, float, float]:
    """``(value, ci_low, ci_high)`` of ``metric`` in a table row (NaN where blank)."""
    return (
        number(row.get(metric)),
        number(row.get(f"{metric}_ci_low")),
        number(row.get(f"{metric}_ci_high")),
    )


def interval_text(value: float, low: float, high: float) -> str:
    """``0.452 [0.361, 0.543]``; the value alone without an interval, ``""`` without a value."""
    if math.isnan(value):
        return ""
    text = f"{value:.3f}"
    if not (math.isnan(low) or math.isnan(high)):
        text += f" [{low:.3f}, {high:.3f}]"
    return text


def order_columns(keys) -> list[tuple[str, ...]]:
    """``(network, weights, ...)`` keys (a third item, the model's name, where there is one):
    networks in first-seen order; within one, trained (or pre-trained) weights first by name,
    its random-init controls after them."""
    keys = list(keys)
    networks = list(dict.fromkeys(k[0] for k in keys))
    return [
        k
        for n in networks
        for k in sorted((k for k in keys if k[0] == n), key=lambda k: (is_control(k[1]), k[1:]))
    ]


def column_key(row: dict) -> tuple[str, str, str]:
    """A cnn row's column in the per-network views: ``(network, weights, model)`` (model blank
    in tables written before they named it)."""
    return (row["network"], row["weights"], row.get("model") or "")


POOLED_SUFFIX = " controls"


def pooled_key(network: str, n: int) -> tuple[str, str, str]:
    """The column of a network's ``n`` (>= 2) controls pooled into one (their spread)."""
    return (network, CONTROL_WEIGHTS, f"{network}: {n}{POOLED_SUFFIX}")


def is_pooled(key: tuple[str, ...]) -> bool:
    """Whether a column key is :func:`pooled_key`'s (several controls), not one model's."""
    return (
        len(key) > 2
        and is_control(key[1])
        and key[2].startswith(f"{key[0]}: ")
        and (key[2].endswith(POOLED_SUFFIX))
    )


def model_label(model: str, network: str) -> str:
    """A row's model for a label: its name, and its network where the name does not start with
    it (``amosnet_random``, ``fractal_caffenet (caffenet)``); the network without a model."""
    model = model or network
    return model if model.startswith(network) else f"{model} ({network})"


def pool_controls(columns: dict) -> dict:
    """``{column key: {x: (value, low, high)}}`` with each network's two or more control
    columns replaced by one, :func:`pooled_key` (in the first control's place), whose ``x`` is
    ``(median, min, max, n)`` over the ``n`` controls that have it: what untrained networks of
    the architecture get, seed to seed."""
    import statistics

    pools: dict = {}
    for network in dict.fromkeys(k[0] for k in columns):
        controls = [k for k in columns if k[0] == network and is_control(k[1])]
        if len(controls) < 2:
            continue
        pooled: dict = {}
        for x in dict.fromkeys(x for k in controls for x in columns[k]):
            values = [columns[k][x][0] for k in controls if x in columns[k]]
            values = [v for v in values if not math.isnan(v)]
            if values:
                pooled[x] = (statistics.median(values), min(values), max(values), len(values))
        pools[controls[0]] = (pooled_key(network, len(controls)), pooled)
        pools.update({k: None for k in controls[1:]})
    out: dict = {}
    for key, cells in columns.items():
        if key not in pools:
            out[key] = cells
        elif pools[key] is not None:
            out[pools[key][0]] = pools[key][1]
    return out


def column_name(key: tuple[str, ...]) -> str:
    """A column's header: the model and its weights, ``amosnet_random (random)``; the network
    too where the model's name does not start with it, ``mynet (amosnet, tr:x)``; the network
    for a key without a model, ``amosnet (random)``."""
    network, weights = key[0], short_weights(key[1])
    model = (key[2] if len(key) > 2 else "") or network
    if model.startswith(network):
        return f"{model} ({weights})"
    return f"{model} ({network}, {weights})"


def subplots(*args, figsize: tuple[float, float], dpi: int, **kwargs):
    """``(figure, axes)`` as ``pyplot.subplots`` gives them, on a bare :class:`Figure` (no pyplot:
    its global state is not shared with the other jobs that may run in the same process)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi)
    return fig, fig.subplots(*args, **kwargs)
