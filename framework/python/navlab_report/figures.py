"""The report's figures (matplotlib, Agg). Every figure is written as PNG and
SVG with fixed ids and no date, so the same run gives the same files."""
import math
import os
import warnings
from collections import OrderedDict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import patches  # noqa: E402
from scipy import stats as sps  # noqa: E402

DPI = 80
STRATEGY_COLOURS = {
    "direct": "#1b9e77", "focal": "#66a61e", "directed": "#a6d854", "chaining": "#e6ab02",
    "scanning": "#7570b3", "thigmotaxis": "#d95f02", "random": "#999999",
    "perseverance": "#e7298a", "unclassified": "#dddddd",
}

plt.rcParams.update({
    "svg.hashsalt": "navlab-report",
    "svg.fonttype": "none",
    "font.size": 8,
    "axes.titlesize": 8,
    "axes.labelsize": 8,
    "legend.fontsize": 7,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "figure.dpi": DPI,
    "savefig.dpi": DPI,
    "path.simplify": True,
})


def colour(i):
    return plt.get_cmap("tab10")(i % 10)


def save(fig, out_dir, name, written):
    """Writes name.png and name.svg (temporary file, then rename); returns name."""
    for ext, meta in (("png", {"Software": None}),
                      ("svg", {"Date": None, "Creator": "navlab report"})):
        path = os.path.join(out_dir, f"{name}.{ext}")
        tmp = os.path.join(out_dir, f".{name}.{ext}.tmp")
        fig.savefig(tmp, format=ext, metadata=meta)
        os.replace(tmp, path)
        written.append(f"{name}.{ext}")
    plt.close(fig)
    return name


def mean_ci(matrix):
    """Column means and 95% t half-widths of a (trials x points) array (NaN skipped)."""
    m = np.asarray(matrix, dtype=float)
    n = np.sum(~np.isnan(m), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(m, axis=0) if m.size else np.array([])
        sd = np.nanstd(m, axis=0, ddof=1) if m.shape[0] > 1 else np.full(m.shape[1], np.nan)
        q = np.where(n > 1, sps.t.ppf(0.975, np.maximum(n - 1, 1)), np.nan)
        half = q * sd / np.sqrt(n)
    return mean, half, n


# ------------------------------------------------------------- learning curves

def curves_figure(curves, phases, x_label, title):
    """curves: list of (group, index, x, {measure: (mean, half)}); phases:
    [(name, start x, learns)] for shading (episode axis only)."""
    measures = [("success", "success (share)"), ("latency", "latency (steps)"),
                ("return", "return")]
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2))
    for ax, (m, label) in zip(axes, measures):
        for g, i, x, series in curves:
            if m not in series:
                continue
            mean, half = series[m]
            lo, hi = mean - np.nan_to_num(half), mean + np.nan_to_num(half)
            if m == "success":  # a share: the band stays within [0, 1]
                lo, hi = np.clip(lo, 0, 1), np.clip(hi, 0, 1)
            ax.plot(x, mean, color=colour(i), lw=1.2, label=g)
            ax.fill_between(x, lo, hi, color=colour(i), alpha=0.2, lw=0)
        for k, (name, start, end, learns) in enumerate(phases):
            if not learns:
                ax.axvspan(start, end, color="#000000", alpha=0.06, lw=0)
            if k:
                ax.axvline(start, color="#888888", lw=0.6, ls=":")
        ax.set_xlabel(x_label)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, lw=0.5)
    if phases:
        ymax = axes[0].get_ylim()[1]
        for name, start, end, learns in phases:
            axes[0].text(start, ymax, " " + name, fontsize=6, va="top", ha="left",
                         color="#555555")
    axes[0].legend(loc="lower right")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------- per-phase measures

def phase_figure(groups, measures, values, title, units):
    """groups: labels in x order; values[(group, measure)] = list of platform
    values; measures: names. Points per platform, mean and 95% t CI."""
    ncols = min(5, max(1, len(measures)))
    nrows = max(1, math.ceil(len(measures) / ncols))
    width = max(1.6, 0.55 * len(groups) + 0.9)
    fig, axes = plt.subplots(nrows, ncols, figsize=(width * ncols, 2.4 * nrows + 0.6),
                             squeeze=False)
    for k, m in enumerate(measures):
        ax = axes[k // ncols][k % ncols]
        for i, g in enumerate(groups):
            v = np.asarray(values.get((g, m), []), dtype=float)
            v = v[~np.isnan(v)]
            if not len(v):
                continue
            offs = np.linspace(-0.18, 0.18, len(v)) if len(v) > 1 else np.zeros(1)
            ax.plot(i + offs, v, "o", ms=3, color=colour(i), alpha=0.65, mew=0)
            mean, half, _ = mean_ci(v.reshape(-1, 1))
            ax.errorbar([i + 0.32], mean, yerr=np.nan_to_num(half), fmt="o", ms=3.5,
                        color="black", capsize=2, lw=0.9)
        ax.set_xticks(range(len(groups)))
        ax.set_xticklabels(groups, rotation=30 if len(groups) > 2 else 0, ha="right"
                           if len(groups) > 2 else "center")
        ax.set_xlim(-0.6, len(groups) - 0.3)
        ax.set_title(m.replace("_", " ") + (f"\n({units[m]})" if units.get(m) else ""))
        ax.grid(axis="y", alpha=0.3, lw=0.5)
    for k in range(len(measures), nrows * ncols):
        axes[k // ncols][k % ncols].axis("off")
    fig.suptitle(title, fontsize=9, y=1 - 0.08 / fig.get_figheight(), va="top")
    # fixed margins (in inches): tight_layout costs as much as drawing this grid
    height = fig.get_figheight()
    fig.subplots_adjust(left=0.5 / fig.get_figwidth(), right=0.99, bottom=0.5 / height,
                        top=1 - 0.65 / height, wspace=0.35, hspace=0.75)
    return fig


# ------------------------------------------------------------- strategies

def strategy_figure(groups, blocks, strategies, title):
    """blocks[group] = list of (phase, label, {strategy: share}) in order."""
    fig, axes = plt.subplots(len(groups), 1, figsize=(10, 1.6 * len(groups) + 0.8),
                             squeeze=False)
    for row, g in enumerate(groups):
        ax = axes[row][0]
        bl = blocks.get(g, [])
        x = np.arange(len(bl))
        bottom = np.zeros(len(bl))
        for s in strategies:
            h = np.array([b[2].get(s, 0.0) for b in bl])
            ax.bar(x, h, bottom=bottom, width=0.85, color=STRATEGY_COLOURS.get(s, "#444444"),
                   label=s if row == 0 else None, lw=0)
            bottom += h
        prev = None
        for k, b in enumerate(bl):
            if b[0] != prev:
                if prev is not None:
                    ax.axvline(k - 0.5, color="black", lw=0.8)
                ax.text(k - 0.4, 1.02, b[0], fontsize=6.5, va="bottom")
                prev = b[0]
        ax.set_xticks(x)
        ax.set_xticklabels([b[1] for b in bl], rotation=90, fontsize=5.5)
        ax.set_ylim(0, 1)
        ax.set_xlim(-0.6, max(len(bl), 1) - 0.4)
        ax.set_ylabel(g, rotation=0, ha="right", va="center")
    fig.legend(loc="upper center", ncol=min(9, len(strategies)), frameon=False,
               bbox_to_anchor=(0.5, 1.0))
    fig.suptitle(title, fontsize=9, y=0.01, va="bottom")
    fig.tight_layout(rect=(0, 0.03, 1, 0.93))
    return fig


# ------------------------------------------------------------- pools and paths

def draw_arena(ax, arena, landmark=True):
    c, R = arena["centre"], arena["radius"]
    if arena["shape"] == "circle":
        ax.add_patch(patches.Circle(c, R, fill=False, lw=1.0, color="#333333"))
        if landmark and "landmark" in arena:
            start, frac = arena["landmark"]
            ax.add_patch(patches.Arc(c, 2 * R, 2 * R, theta1=math.degrees(start),
                                     theta2=math.degrees(start + 2 * math.pi * frac),
                                     lw=3.5, color="#e69f00"))
    else:
        ax.add_patch(patches.Rectangle((c[0] - R, c[1] - R), 2 * R, 2 * R, fill=False,
                                       lw=1.0, color="#333333"))
        if landmark and "poster" in arena:
            wall, centre, width = arena["poster"]
            lo, hi = centre - width / 2, centre + width / 2
            if wall == "north":
                pts = [(c[0] - R + 2 * R * lo, c[1] + R), (c[0] - R + 2 * R * hi, c[1] + R)]
            elif wall == "east":
                pts = [(c[0] + R, c[1] + R - 2 * R * lo), (c[0] + R, c[1] + R - 2 * R * hi)]
            elif wall == "south":
                pts = [(c[0] + R - 2 * R * lo, c[1] - R), (c[0] + R - 2 * R * hi, c[1] - R)]
            else:
                pts = [(c[0] - R, c[1] - R + 2 * R * lo), (c[0] - R, c[1] - R + 2 * R * hi)]
            ax.plot([p[0] for p in pts], [p[1] for p in pts], lw=3.5, color="#e69f00",
                    solid_capstyle="butt")
    m = R * 1.06
    ax.set_xlim(c[0] - m, c[0] + m)
    ax.set_ylim(c[1] - m, c[1] + m)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for spine in ax.spines.values():  # the pool is the frame
        spine.set_visible(False)


def draw_platform(ax, xy, r, present=True, style="current"):
    if style == "old":
        ax.add_patch(patches.Circle(xy, r, fill=False, lw=1.0, ls=":", color="#666666"))
    else:
        ax.add_patch(patches.Circle(xy, r, fill=present, lw=1.0, ls="-" if present else "--",
                                    color="#0072b2", alpha=0.55 if present else 1.0))


def gallery_figure(rows, title):
    """rows: list of (group, [panel dicts: arena, path (x, y arrays), platform,
    radius, present, old (xy or None), title]); a None panel is left empty."""
    ncols = max([len(p) for _, p in rows] + [1])
    fig, axes = plt.subplots(len(rows), ncols, figsize=(1.9 * ncols + 0.6, 2.0 * len(rows)),
                             squeeze=False)
    for r, (g, panels) in enumerate(rows):
        for k in range(ncols):
            ax = axes[r][k]
            p = panels[k] if k < len(panels) else None
            if p is None:
                ax.axis("off")
                continue
            if p["arena"]:
                draw_arena(ax, p["arena"])
            else:
                ax.set_aspect("equal")
                ax.set_xticks([])
                ax.set_yticks([])
            if p["old"] is not None:
                draw_platform(ax, p["old"], p["radius"], style="old")
            if p["platform"] is not None:
                draw_platform(ax, p["platform"], p["radius"], p["present"])
            x, y = p["path"]
            ax.plot(x, y, lw=0.7, color=colour(p["colour"]))
            ax.plot(x[:1], y[:1], "o", ms=3.5, color="#009e73")
            ax.plot(x[-1:], y[-1:], "x", ms=3.5, color="#d55e00")
            ax.set_title(p["title"], fontsize=6.5)
            if k == 0:
                ax.set_ylabel(g, fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig


def occupancy_figure(panels, title):
    """panels: list of dicts group, arena, hist (2-D shares), extent, ref, probe
    (platform xy or None), radius, n (samples), rotated."""
    n = max(1, len(panels))
    fig, axes = plt.subplots(1, n, figsize=(3.0 * n + 1.0, 3.2), squeeze=False)
    cmap = plt.get_cmap("magma").copy()
    cmap.set_bad("white")
    vmax = max([float(np.nanmax(p["hist"])) for p in panels if np.isfinite(
        np.nanmax(p["hist"]))] + [1e-9])
    im = None
    for ax, p in zip(axes[0], panels):
        im = ax.imshow(p["hist"].T, origin="lower", extent=p["extent"], cmap=cmap,
                       norm=matplotlib.colors.PowerNorm(0.5, vmin=0, vmax=vmax),
                       interpolation="nearest")
        draw_arena(ax, p["arena"], landmark=not p["rotated"])
        if p["ref"] is not None:  # the quadrant boundaries about the acquisition platform
            c, R = p["arena"]["centre"], p["arena"]["radius"]
            q = math.atan2(p["ref"][1] - c[1], p["ref"][0] - c[0])
            for k in range(4):
                a = q + math.pi / 4 + k * math.pi / 2
                reach = R if p["arena"]["shape"] == "circle" else R * math.sqrt(2)
                ax.plot([c[0], c[0] + reach * math.cos(a)], [c[1], c[1] + reach * math.sin(a)],
                        lw=0.5, ls="--", color="#88ccee")
        if p["ref"] is not None:
            draw_platform(ax, p["ref"], p["radius"], style="old")
        if p["probe"] is not None:
            draw_platform(ax, p["probe"], p["radius"], present=False)
        ax.set_title(f"{p['group']}\n{p['n']} samples", fontsize=7)
    if im is not None:
        fig.colorbar(im, ax=list(axes[0]), shrink=0.8, label="share of samples per bin")
    fig.suptitle(title, fontsize=8)
    return fig


# ------------------------------------------------------------- inside the agents

def attention_figure(maps, path, arena, platform, title):
    """maps: {(layer, head): 2-D array [step, lag]}; path: (x, y) or None."""
    layers = sorted({k[0] for k in maps})
    heads = sorted({k[1] for k in maps})
    ncols = len(heads) + (1 if path is not None else 0)
    fig, axes = plt.subplots(len(layers), ncols, figsize=(1.9 * ncols + 0.8,
                                                         2.2 * len(layers)), squeeze=False)
    im = None
    # One colour scale for every panel, up to the largest weight shown: a
    # fixed 0..1 scale hides the structure of spread-out attention (a
    # uniform window of 45 keys is 0.022 everywhere).
    finite = [np.nanmax(m) for m in maps.values() if m is not None and np.isfinite(m).any()]
    vmax = max(finite) if finite else 1.0
    for r, layer in enumerate(layers):
        for c, head in enumerate(heads):
            ax = axes[r][c]
            m = maps.get((layer, head))
            if m is None:
                ax.axis("off")
                continue
            im = ax.imshow(m, aspect="auto", origin="upper", cmap="viridis", vmin=0,
                           vmax=vmax,
                           interpolation="nearest", extent=(-0.5, m.shape[1] - 0.5,
                                                            m.shape[0] - 0.5, -0.5))
            ax.set_title(f"layer {layer}, head {head}", fontsize=7)
            if r == len(layers) - 1:
                ax.set_xlabel("lag (steps back)")
            if c == 0:
                ax.set_ylabel("step")
        if path is not None:
            ax = axes[r][-1]
            if r == 0:
                if arena:
                    draw_arena(ax, arena)
                if platform is not None:
                    draw_platform(ax, platform[:2], platform[2])
                ax.plot(path[0], path[1], lw=0.8, color="#333333")
                ax.plot(path[0][:1], path[1][:1], "o", ms=3.5, color="#009e73")
                ax.set_title("the episode's path", fontsize=7)
            else:
                ax.axis("off")
    if im is not None:
        fig.colorbar(im, ax=[a for row in axes for a in row[:len(heads)]], shrink=0.8,
                     label=f"attention weight (0 to the largest, {vmax:.3g})")
    fig.suptitle(title, fontsize=8)
    return fig


def hidden_figure(proj, episodes, steps, dist, explained, title):
    """proj: (n, 2) PCA projection; episodes, steps, dist: per row."""
    fig, axes = plt.subplots(1, 2, figsize=(8.5, 3.4))
    for ax, c, label in ((axes[0], steps, "step"), (axes[1], dist, "distance to platform")):
        for e in sorted(set(episodes.tolist())):
            sel = episodes == e
            ax.plot(proj[sel, 0], proj[sel, 1], lw=0.4, color="#aaaaaa", zorder=1)
        sc = ax.scatter(proj[:, 0], proj[:, 1], c=c, s=6, cmap="viridis", zorder=2, lw=0)
        fig.colorbar(sc, ax=ax, label=label)
        ax.set_xlabel(f"PC1 ({100 * explained[0]:.0f}% of variance)")
        ax.set_ylabel(f"PC2 ({100 * explained[1]:.0f}%)")
        ax.grid(alpha=0.3, lw=0.5)
    fig.suptitle(title, fontsize=8)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------- the paper's strategy

def centre_scan_figure(curves, evals, parts):
    """curves[group] = [((phase, block, first, last), shares, n), ...];
    evals[group] = {name: (shares, n)}. Left: the whole strategy's share over
    training blocks; right: each part's share in the last block and in each
    evaluation."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 3.6),
                                      gridspec_kw=dict(width_ratios=(3, 2)))
    groups = list(OrderedDict.fromkeys(list(curves) + list(evals)))
    for i, g in enumerate(groups):
        cur = curves.get(g, [])
        if cur:
            x = [(k[2] + k[3]) / 2 for k, _, _ in cur]
            left.plot(x, [s["all"] for _, s, _ in cur], "o-", ms=3, color=colour(i), label=g)
    left.set_xlabel("episode (middle of the block)")
    left.set_ylabel("share of recorded episodes")
    left.set_ylim(-0.02, 1.02)
    left.set_title("centre-scan-cue while training", fontsize=9)
    if any(curves.values()):
        left.legend(fontsize=7, frameon=False)
    keys = ("all",) + tuple(parts)
    bars = []
    for i, g in enumerate(groups):
        if curves.get(g):
            bars.append((f"{g}\nlast block", curves[g][-1][1], i))
        for ev, (sh, _) in evals.get(g, {}).items():
            bars.append((f"{g}\n{ev}", sh, i))
    width = 0.8 / max(len(bars), 1)
    for j, (label, sh, i) in enumerate(bars):
        xs = np.arange(len(keys)) + (j - (len(bars) - 1) / 2) * width
        right.bar(xs, [sh.get(k, 0.0) for k in keys], width=width * 0.95, color=colour(i),
                  alpha=1.0 if "last block" in label else 0.55, label=label.replace("\n", ", "))
    right.set_xticks(np.arange(len(keys)))
    right.set_xticklabels(["centre-scan-cue" if k == "all" else k for k in keys], fontsize=7)
    right.set_ylim(0, 1.02)
    right.set_title("its parts", fontsize=9)
    if bars:
        right.legend(fontsize=6, frameon=False)
    fig.tight_layout()
    return fig
