"""The experiment figures (matplotlib, an optional extra: ``pip install 'khc[plot]'``).

One figure per set, as the paper's: four panels (success ratio, path relative cost, relative
error, planning time per request) against sigma (sets 1, 2) or the number of cells (set 3), one
line per planner, means with standard deviations as error bars (none for the success ratio);
the planning-time panel also draws the initialisation times (init-HP, init-TLP) dashed.
"""

from __future__ import annotations

from pathlib import Path

from khc.errors import UsageError

COLOURS = {"hp": "tab:blue", "tlp": "tab:orange", "fp": "tab:green"}


def available() -> bool:
    import importlib.util

    return importlib.util.find_spec("matplotlib") is not None


def set_figure(rows: list[dict], set_no: int, out: Path) -> Path:
    """Draw set ``set_no``'s figure from its rows into ``out`` (PNG); returns the path."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise UsageError("plots need matplotlib: pip install 'khc[plot]'") from exc
    mine = [r for r in rows if int(r["set"]) == set_no]
    xkey = "cells" if set_no == 3 else "sigma"
    xlabel = "cells" if set_no == 3 else "σ of the observation kernel"
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5))
    panels = (("success_ratio", None, "success ratio"),
              ("path_relative_cost_mean", "path_relative_cost_std", "path relative cost"),
              ("relative_error_mean", "relative_error_std", "relative error"),
              ("planning_time_s_mean", "planning_time_s_std", "planning time per request (s)"))
    for ax, (mean, std, label) in zip(axes.flat, panels):
        for planner in ("hp", "tlp", "fp"):
            pts = sorted((r[xkey], r[mean], r[std] if std else None) for r in mine
                         if r["planner"] == planner and r[mean] is not None)
            if not pts:
                continue
            xs = [p[0] for p in pts]
            ys = [p[1] for p in pts]
            err = [p[2] or 0.0 for p in pts] if std else None
            ax.errorbar(xs, ys, yerr=err, marker="o", capsize=3, color=COLOURS[planner],
                        label=planner.upper())
            if mean == "planning_time_s_mean" and planner != "fp":
                init = sorted((r[xkey], r["init_time_s"]) for r in mine
                              if r["planner"] == planner and r["init_time_s"] is not None)
                if init:
                    ax.plot([p[0] for p in init], [p[1] for p in init], linestyle="--",
                            marker="x", color=COLOURS[planner], label=f"init-{planner.upper()}")
        if mean == "planning_time_s_mean":
            ax.set_yscale("log")
        if mean == "success_ratio":
            ax.set_ylim(-0.02, 1.05)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    belief = "uniform initial belief" if set_no == 2 else "known initial state"
    fig.suptitle(f"Set {set_no}: {belief}" + (", σ = 0.2" if set_no == 3 else
                                               ", 128 cells"))
    fig.tight_layout()
    path = out / f"set{set_no}.png"
    tmp = path.with_suffix(".png.tmp")
    fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path
