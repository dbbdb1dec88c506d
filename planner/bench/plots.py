"""Box plots of the paper report (matplotlib, the optional ``bench`` extra).

Each figure has two panels, planning time and total path time, with one box per planner (or
variant) in every group; only solved, verified runs are drawn, and each group's label says how
many of its runs that is, so a missing box is never a silent one.
"""
from __future__ import annotations

import io
from pathlib import Path

from ..files import atomic_write_bytes

COLOURS = {"LRCG": "#d62728", "CBS-MP": "#1f77b4", "PBS": "#2ca02c", "LNS": "#9467bd", "CBS": "#ff7f0e",
           "LRCG-NSE": "#8c564b", "LRCG-NPP": "#e377c2"}


def colour(name: str) -> str:
    return COLOURS.get(name, "#7f7f7f")


def available() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def box_figure(path: Path, title: str, groups: list[str], series: dict[str, list[list[float]]],
               ylabels: tuple[str, str], counts: dict[str, list[str]] | None = None,
               log_first: bool = True, reference: tuple[float | None, float | None] = (None, None)) -> None:
    """series[name][panel * len(groups) + g] holds the values of group g in panel 0 or 1;
    ``reference`` draws a dashed line per panel (the full method, or the mean)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(series)
    width = 0.8 / max(1, len(names))
    fig, axes = plt.subplots(1, 2, figsize=(max(8, 1.6 * len(groups) * max(1, len(names)) ** 0.5 + 4), 4.2))
    for panel, ax in enumerate(axes):
        for k, name in enumerate(names):
            data = series[name][panel * len(groups):(panel + 1) * len(groups)]
            pos = [g + (k - (len(names) - 1) / 2) * width for g in range(len(groups))]
            keep = [(p, d) for p, d in zip(pos, data) if d]
            if not keep:
                continue
            bp = ax.boxplot([d for _, d in keep], positions=[p for p, _ in keep], widths=width * 0.85,
                            patch_artist=True, manage_ticks=False, flierprops={"marker": "o", "markersize": 3})
            for box in bp["boxes"]:
                box.set_facecolor(colour(name))
                box.set_alpha(0.55)
            ax.plot([], [], color=colour(name), linewidth=6, alpha=0.55, label=name)
        if reference[panel] is not None:
            ax.axhline(reference[panel], color="black", linestyle="--", linewidth=1)
        labels = groups
        if counts:
            labels = [g + "\n" + " ".join(counts[n][g_i] for n in names) for g_i, g in enumerate(groups)]
        ax.set_xticks(range(len(groups)), labels, fontsize=7)
        ax.set_ylabel(ylabels[panel])
        if panel == 0 and log_first:
            ax.set_yscale("log")
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(Path(path), buf.getvalue())
