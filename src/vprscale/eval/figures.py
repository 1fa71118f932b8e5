"""Figures: the precision-recall curves of a pair (rule ``pr_figure``) and the encoder comparison
(drawn by :func:`vprscale.eval.tables.encoder_table`)."""

from __future__ import annotations

import json

from vprscale.eval.style import (
    baseline_style,
    is_control,
    model_label,
    network_colour,
    short_weights,
    subplots,
)
from vprscale.io import atomic_path


def pr_label(rec: dict) -> str:
    """A curve's label that tells rows apart: method, network, layer, encoder and the weights
    (``cnn amosnet_random conv5/none [random]``; the model's name, and its network where the
    name does not start with it), with its auc."""
    parts = [rec["method"]]
    if rec.get("network"):
        parts.append(model_label(rec.get("model", ""), rec["network"]))
        parts.append("/".join(x for x in (rec.get("layer"), rec.get("encoder")) if x))
        if rec.get("weights"):
            parts.append(f"[{short_weights(rec['weights'])}]")
    return " ".join(p for p in parts if p) + f" (AUC {rec['auc']:.3f})"


def pr_figure(conf: dict, inputs: dict, output: str) -> None:
    """Rule ``pr_figure``: the PR curves (recall over queries with a true match) of several
    methods on one pair, with their ``auc`` and weights in the legend (outside the axes, so it
    covers no curve). Networks have their colour (:mod:`vprscale.eval.style`), a random-init
    control its network's colour dashed and faint; baselines their reference-line styles.

    Args:
        conf: none (``{}``).
        inputs: ``records``, the pair's evaluation records (``.json``), one curve each.
        output: the figure (``.png``).
    """

    fig, ax = subplots(figsize=(8.2, 4.2), dpi=120)
    title = ""
    for path in inputs["records"]:
        with open(path) as fh:
            rec = json.load(fh)
        if rec.get("network"):
            control = is_control(rec.get("weights", ""))
            style = {
                "color": network_colour(rec["network"]),
                "linestyle": "--" if control else "-",
                "alpha": 0.55 if control else 1.0,
            }
        else:
            colour, dash = baseline_style(rec["method"])
            style = {"color": colour, "linestyle": dash}
        ax.plot(rec["curve"]["recall"], rec["curve"]["precision"], label=pr_label(rec), **style)
        title = f"{rec['dataset']}: {rec['reference']} (ref) vs {rec['query']} (query)"
    ax.set(xlabel="recall", ylabel="precision", xlim=(0, 1), ylim=(0, 1.02), title=title)
    ax.title.set_fontsize(9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.tight_layout()
    with atomic_path(output) as tmp:
        fig.savefig(tmp, format="png")


def encoder_figure(dataset: str, encoders: list[str], rows: list[dict], output) -> None:
    """Grouped bars (the paper's Figure 5): one panel per pair, a group per network and weights,
    a bar per encoder (auc at the network's last conv layer), with the rows' bootstrap intervals
    as error bars where the table has them."""
    import numpy as np

    pairs = list(dict.fromkeys((r["reference"], r["query"]) for r in rows)) or [("", "")]
    ncols = min(3, len(pairs))
    nrows = -(-len(pairs) // ncols)
    fig, axes = subplots(nrows, ncols, figsize=(4.4 * ncols, 3.6 * nrows), dpi=110, squeeze=False)
    width = 0.8 / max(len(encoders), 1)
    for ax, pair in zip(axes.flat, pairs, strict=False):
        sub = [r for r in rows if (r["reference"], r["query"]) == pair]
        x = np.arange(len(sub))
        for i, enc in enumerate(encoders):
            values = np.array([r[enc] if isinstance(r[enc], float) else 0.0 for r in sub])
            low = [r.get(f"{enc}_ci_low") for r in sub]
            high = [r.get(f"{enc}_ci_high") for r in sub]
            yerr = None
            if all(isinstance(v, float) for v in low + high) and sub:  # the bootstrap interval
                yerr = np.clip([values - np.array(low), np.array(high) - values], 0, None)
            ax.bar(
                x + (i - (len(encoders) - 1) / 2) * width,
                values,
                width,
                label=enc,
                yerr=yerr,
                error_kw={"elinewidth": 0.6, "capsize": 1.5},
            )
        ax.set_xticks(x)
        ax.set_xticklabels(
            [
                f"{r.get('model') or r['network']} {r['layer']}\n{short_weights(r['weights'])}"
                for r in sub
            ],
            fontsize=6,
            rotation=30,
            ha="right",
        )
        ax.set(ylabel="auc", ylim=(0, 1), title=f"{pair[0]} -> {pair[1]}")
        ax.title.set_fontsize(9)
        ax.grid(axis="y", alpha=0.3)
    for ax in list(axes.flat)[len(pairs) :]:
        ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper right", ncol=len(encoders), fontsize=7, frameon=False)
    fig.suptitle(f"{dataset}: encoders on the last conv layer", fontsize=10, x=0.02, ha="left")
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    with atomic_path(output) as tmp:
        fig.savefig(tmp, format="png")
