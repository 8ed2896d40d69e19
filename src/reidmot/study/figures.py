"""Figures of the study, drawn from its tables (never from fresh runs): PNG plus the CSV behind it.

:func:`paired_difference_figure`: one panel per compared metric; every compared row a point per scenario (and
``all``) at its mean ``row − baseline`` difference with its raw 95 % interval, filled when the corrected verdict
is an effect; rows grouped by family; the zero line is the baseline. Labelled with the machine and the backend
that produced the cells. :func:`publish_figures` copies the study's figures beside a README.
"""

from __future__ import annotations

from pathlib import Path

from reidmot.data.atomic import atomic_write_bytes, atomic_write_csv
from reidmot.study.engine import machine_label
from reidmot.study.statistics import DIFF_METRICS, HIGHER_IS_BETTER


def paired_difference_figure(diff_rows: list[dict], out_png, title: str, backend: str, machine: str | None = None):
    """Write ``out_png`` and ``out_png`` with ``.csv`` (the plotted rows); returns both paths.

    One panel per metric of :data:`DIFF_METRICS`, side by side; one line per compared row, grouped by family
    (rows of a family together, the family named on the left); a point per scenario at the mean difference of the
    test block with its raw 95 % interval, filled when the Holm-corrected verdict is an effect, hollow otherwise.
    The identity-switch panels use a symmetric-log axis so that a row with hundreds of extra switches does not
    flatten the others.
    """
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_png = Path(out_png)
    machine = machine or machine_label()
    test = [r for r in diff_rows if r.get("block", "test") == "test"]
    keys = list(dict.fromkeys((r.get("family", ""), r["label"]) for r in test))
    scenarios = list(dict.fromkeys(r["scenario"] for r in test))
    n_by_sc = {r["scenario"]: r["n"] for r in test}
    by = {(r.get("family", ""), r["label"], r["scenario"], r["metric"]): r for r in test}
    plot_h = max(1.2, 0.3 * len(keys) * max(1.0, 0.45 * len(scenarios)))
    height = plot_h + 2.3  # inches: title 0.7, axis labels 0.8, legend 0.8 (fixed, so nothing is cut or squeezed)
    width = 2.9 * len(DIFF_METRICS) + 2.6
    fig, axes = plt.subplots(1, len(DIFF_METRICS), figsize=(width, height), sharey=True, squeeze=False)
    fig.subplots_adjust(left=2.4 / width, right=1 - 0.15 / width, top=1 - 0.7 / height, bottom=1.6 / height,
                        wspace=0.12)
    axes = axes[0]
    colours = plt.get_cmap("tab10")
    step = 0.8 / max(len(scenarios), 1)
    plotted = []
    for ax, metric in zip(axes, DIFF_METRICS, strict=True):
        ax.axvline(0.0, color="0.3", lw=1, ls="--")
        for j, sc in enumerate(scenarios):
            for i, (fam, label) in enumerate(keys):
                r = by.get((fam, label, sc, metric))
                if r is None:
                    continue
                y = i - 0.4 + step * (j + 0.5)
                lo, hi = r["lo"], r["hi"]
                xerr = None if lo != lo else [[r["diff"] - lo], [hi - r["diff"]]]
                effect = r.get("verdict", "") in ("helps", "hurts")
                c = colours(j % 10)
                ax.errorbar(r["diff"], y, xerr=xerr, fmt="o", ms=4.5, capsize=2.5, color=c, lw=1.1,
                            mfc=c if effect else "white", mec=c,
                            label=f"{sc} (n = {n_by_sc[sc]})" if (i == 0 and metric == DIFF_METRICS[0]) else None)
                plotted.append({**r, "y": y})
        if metric.startswith("IDSW"):
            ax.set_xscale("symlog", linthresh=1.0 if metric == "IDSW" else 2.0)
        better = "→ better" if HIGHER_IS_BETTER[metric] else "← better (fewer)"
        unit = {"IDSW": "switches", "IDSW_per100": "switches per 100 ids"}.get(metric, "points")
        name = {"IDSW_per100": "IDSW / 100 ids"}.get(metric, metric)
        ax.set_title(name, fontsize=10)
        ax.set_xlabel(f"Δ ({unit}), row − baseline\n{better}", fontsize=8)
        ax.grid(axis="x", alpha=0.3)
        ax.tick_params(axis="x", labelsize=7)
    axes[0].set_yticks(range(len(keys)))
    axes[0].set_yticklabels([f"{label}" for _, label in keys], fontsize=8)
    axes[0].set_ylim(len(keys) - 0.5, -0.5)
    fams = [f for f, _ in keys]
    for f in dict.fromkeys(fams):  # a line between families, the family's name at its first row
        first = fams.index(f)
        for ax in axes:
            if first:
                ax.axhline(first - 0.5, color="0.5", lw=0.8)
        axes[0].annotate(f"{f} family" if f else "", xy=(0, first - 0.45), xycoords=("axes fraction", "data"),
                         xytext=(-4, 0), textcoords="offset points", ha="right", va="top", fontsize=7,
                         fontstyle="italic", color="0.35", annotation_clip=False)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.suptitle(f"{title}: paired differences (test seeds), raw 95 % intervals; filled = effect after Holm "
                 f"correction within the family\n{machine}, backend {backend}", fontsize=9)
    fig.legend(handles, labels, loc="lower center", ncol=max(1, len(scenarios)), fontsize=8, title="scenario",
               title_fontsize=8, bbox_to_anchor=(0.5, 0.02 / height))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    atomic_write_bytes(out_png, buf.getvalue())
    csv_path = out_png.with_suffix(".csv")
    atomic_write_csv(csv_path, plotted, ["family", "scenario", "label", "metric", "n", "diff", "lo", "hi", "p_holm",
                                         "verdict", "y"])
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

