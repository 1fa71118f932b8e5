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


def order_columns(keys) -> list[tuple[str, str]]:
    """(network, weights) keys: networks in first-seen order; within one, trained (or
    pre-trained) weights first by name, its random-init control after them."""
    keys = list(keys)
    networks = list(dict.fromkeys(n for n, _ in keys))
    return [
        k
        for n in networks
        for k in sorted((k for k in keys if k[0] == n), key=lambda k: (is_control(k[1]), k[1]))
    ]


def subplots(*args, figsize: tuple[float, float], dpi: int, **kwargs):
    """``(figure, axes)`` as ``pyplot.subplots`` gives them, on a bare :class:`Figure` (no pyplot:
    its global state is not shared with the other jobs that may run in the same process)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi)
    return fig, fig.subplots(*args, **kwargs)
