"""The paper's Figures 2 and 3 from a benchmark summary (matplotlib, small PNGs)."""

from __future__ import annotations

import os

STAGE_LABELS = {
    "t_ess": "ESS",
    "t_order": "render order",
    "t_lists": "lists",
    "t_minimise": "minimisation",
    "t_transfer": "transfer",
    "t_render": "render",
    "t_composite": "composite",
}
STYLE = {"bricked": "-", "bricked-paper": "--"}


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise ImportError("plots need matplotlib: pip install 'lfdvr[plots]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _numeric_bricks(rows):
    return sorted(
        {r["brick"] for r in rows if r["brick"] is not None and r["brick_request"] != "auto"}
    )


def figure2(summary: list[dict], study: str, path: str) -> str | None:
    """Total time vs brick size, a line per view count and brick renderer; octree and naive
    as flat lines of the same colour; a panel per (shading, total resolution)."""
    plt = _pyplot()
    from matplotlib import ticker

    rows = [s for s in summary if s["study"] == study]
    if len(_numeric_bricks(rows)) < 2:
        return None
    panels = sorted({(s["shading"], s["total"]) for s in rows})
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4), squeeze=False)
    counts = sorted({s["view_count"] for s in rows})
    colours = {n: plt.cm.viridis(i / max(len(counts) - 1, 1)) for i, n in enumerate(counts)}
    for ax, (shading, total) in zip(axes[0], panels):
        sub = [s for s in rows if s["shading"] == shading and s["total"] == total]
        bricks = _numeric_bricks(sub)
        for n in counts:
            for renderer, style in STYLE.items():
                pts = sorted(
                    (s["brick"], s["t_total"])
                    for s in sub
                    if s["view_count"] == n
                    and s["renderer"] == renderer
                    and s["brick_request"] != "auto"
                )
                if pts:
                    ax.plot(
                        *zip(*pts),
                        style,
                        marker="o",
                        ms=3,
                        color=colours[n],
                        label=f"{renderer} {_views(sub, n)}",
                    )
            for renderer, style in (("octree", ":"), ("naive", "-.")):
                t = [
                    s["t_total"] for s in sub if s["view_count"] == n and s["renderer"] == renderer
                ]
                if t and bricks:
                    ax.hlines(
                        t[0],
                        bricks[0],
                        bricks[-1],
                        colors=[colours[n]],
                        linestyles=style,
                        label=f"{renderer} {_views(sub, n)}",
                    )
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        # Plain seconds on the log axis, not powers of ten.
        ax.yaxis.set_major_formatter(ticker.FormatStrFormatter("%g"))
        ax.yaxis.set_minor_formatter(ticker.FormatStrFormatter("%g"))
        ax.tick_params(axis="y", which="minor", labelsize=6)
        ax.set_xticks(bricks, [str(b) for b in bricks])
        ax.set_xlabel("brick size (cells)")
        ax.set_ylabel("time per light field (s)")
        ax.set_title(
            f"{sub[0]['dims']}, {total}² total, shading {'on' if shading else 'off'}", fontsize=9
        )
        ax.grid(True, which="both", alpha=0.3)
    axes[0][-1].legend(fontsize=6, loc="center left", bbox_to_anchor=(1.02, 0.5))
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _views(rows, n):
    for s in rows:
        if s["view_count"] == n:
            return s["views"]
    return str(n)


def figure3(summary: list[dict], study: str, path: str, renderer: str = "bricked") -> str | None:
    """Stacked stage times vs brick size, a panel per view count (first shading / total)."""
    plt = _pyplot()
    rows = [
        s
        for s in summary
        if s["study"] == study and s["renderer"] == renderer and s["brick_request"] != "auto"
    ]
    if len(_numeric_bricks(rows)) < 2:
        return None
    shading, total = sorted({(s["shading"], s["total"]) for s in rows})[0]
    rows = [s for s in rows if s["shading"] == shading and s["total"] == total]
    counts = sorted({s["view_count"] for s in rows})
    fig, axes = plt.subplots(1, len(counts), figsize=(3.2 * len(counts), 3.2), squeeze=False)
    for ax, n in zip(axes[0], counts):
        sub = sorted((s for s in rows if s["view_count"] == n), key=lambda s: s["brick"])
        x = range(len(sub))
        bottom = [0.0] * len(sub)
        for i, (k, label) in enumerate(STAGE_LABELS.items()):
            h = [s[k] for s in sub]
            ax.bar(x, h, bottom=bottom, label=label, color=plt.cm.tab10(i))
            bottom = [b + v for b, v in zip(bottom, h)]
        ax.set_xticks(list(x), [str(s["brick"]) for s in sub])
        ax.set_xlabel("brick size (cells)")
        ax.set_title(f"{_views(sub, n)} views", fontsize=9)
    axes[0][0].set_ylabel("stage time (s)")
    axes[0][-1].legend(fontsize=6, loc="center left", bbox_to_anchor=(1.02, 0.5))
    fig.suptitle(
        f"{rows[0]['dims']}, {total}² total, {renderer}, shading {'on' if shading else 'off'}",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def all_figures(summary: list[dict], out_dir: str) -> list[str]:
    made = []
    for study in sorted({s["study"] for s in summary}):
        for fn, name in ((figure2, "fig2"), (figure3, "fig3")):
            p = fn(summary, study, os.path.join(out_dir, f"{name}_{study}.png"))
            if p:
                made.append(p)
    return made
