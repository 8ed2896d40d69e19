"""Figures of the study, drawn from its tables (never from fresh runs): PNG plus the CSV behind it.

:func:`paired_difference_figure`: for each of HOTA, AssA, IDSW, IDF1 one panel; every appearance row is a
point at its mean ``appearance − geometry`` difference with its 95 % paired-bootstrap interval as a bar,
one colour per scenario (and ``all``); the zero line is the geometry row. Labelled with the machine and
the backend that produced the cells. :func:`publish_figures` copies the study's figures beside a README.
"""

from __future__ import annotations

from pathlib import Path

from reidmot.data.atomic import atomic_write_bytes, atomic_write_csv
from reidmot.study.engine import machine_label
from reidmot.study.statistics import DIFF_METRICS, HIGHER_IS_BETTER


def paired_difference_figure(diff_rows: list[dict], out_png, title: str, backend: str, machine: str | None = None):
    """Write ``out_png`` and ``out_png`` with ``.csv`` (the plotted rows); returns both paths."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_png = Path(out_png)
    machine = machine or machine_label()
    labels = list(dict.fromkeys(r["label"] for r in diff_rows))
    scenarios = list(dict.fromkeys(r["scenario"] for r in diff_rows))
    fig, axes = plt.subplots(2, 2, figsize=(11, 2 * (0.5 * len(labels) + 1.6) + 0.8), sharey=True)
    axes = axes.ravel()
    colours = plt.get_cmap("tab10")
    step = 0.8 / max(len(scenarios), 1)
    plotted = []
    for ax, metric in zip(axes, DIFF_METRICS, strict=True):
        ax.axvline(0.0, color="0.3", lw=1, ls="--")
        for j, sc in enumerate(scenarios):
            for i, label in enumerate(labels):
                r = next((r for r in diff_rows if r["metric"] == metric and r["scenario"] == sc and r["label"] == label),
                         None)
                if r is None:
                    continue
                y = i - 0.4 + step * (j + 0.5)
                lo, hi = r["lo"], r["hi"]
                xerr = None if lo != lo else [[r["diff"] - lo], [hi - r["diff"]]]
                ax.errorbar(r["diff"], y, xerr=xerr, fmt="o", ms=4, capsize=3, color=colours(j % 10),
                            label=sc if (i == 0 and metric == DIFF_METRICS[0]) else None)
                plotted.append({**r, "y": y})
        better = "→ better" if HIGHER_IS_BETTER[metric] else "← better (fewer)"
        unit = "switches" if metric == "IDSW" else "points"
        ax.set_xlabel(f"Δ{metric} ({unit}), appearance − geometry\n{better}", fontsize=9)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(range(len(labels)))
    axes[0].set_yticklabels(labels)
    axes[0].invert_yaxis()
    axes[2].tick_params(labelleft=True)
    fig.legend(loc="upper right", title="scenario", fontsize=8)
    fig.suptitle(f"{title}: paired differences with 95 % bootstrap intervals\n{machine}, backend {backend}", fontsize=10)
    fig.tight_layout(rect=(0, 0, 0.86, 1))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    atomic_write_bytes(out_png, buf.getvalue())
    csv_path = out_png.with_suffix(".csv")
    atomic_write_csv(csv_path, plotted, ["scenario", "label", "metric", "n", "diff", "lo", "hi", "verdict", "y"])
    return out_png, csv_path


FIGURE_NAMES = ("paired_differences", "fps_vs_map", "map_vs_dim", "domain_gap")


def publish_figures(src: Path, dest: Path) -> list[Path]:
    """Copy the study's figures (PNG + CSV) to ``dest`` (beside a README, to be committed); returns the copies."""
    from reidmot.data.atomic import atomic_write_bytes

    copies = []
    for name in FIGURE_NAMES:
        for ext in (".png", ".csv"):
            f = src / f"{name}{ext}"
            if f.is_file():
                target = dest / f.name
                if not target.is_file() or target.read_bytes() != f.read_bytes():
                    target.parent.mkdir(parents=True, exist_ok=True)
                    atomic_write_bytes(target, f.read_bytes())
                copies.append(target)
    return copies

