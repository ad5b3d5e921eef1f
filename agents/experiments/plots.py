"""PNG plots of the experiments (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["calibration_plots", "grasp_plots", "occlusion_plots", "perception_plots"]


def _save(plt: Any, fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def perception_plots(trials_by_scene: dict[str, list[Any]], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    scenes = list(trials_by_scene)
    fig, axes = plt.subplots(2, len(scenes), figsize=(4.5 * len(scenes), 7), squeeze=False)
    for j, scene in enumerate(scenes):
        trials = trials_by_scene[scene]
        cubes = [c for t in trials for c in t.cubes]
        ax = axes[0][j]
        ax.boxplot(
            [[c.before["dz_mm"] for c in cubes], [c.after["dz_mm"] for c in cubes]],
            tick_labels=["perceived", "settled"],
        )
        ax.set_title(f"{scene}: |dz| (mm)")
        ax.set_yscale("symlog", linthresh=0.1)
        ax = axes[1][j]
        ax.boxplot(
            [[c.before["tilt_deg"] for c in cubes], [c.after["tilt_deg"] for c in cubes]],
            tick_labels=["perceived", "settled"],
        )
        ax.set_title(f"{scene}: tilt (deg)")
    fig.suptitle("E1: perceived cubes before and after settling in the simulator")
    paths.append(_save(plt, fig, out / "perception_errors.png"))
    paths.append(_side_views(plt, trials_by_scene, out))
    return paths


def _silhouette(m: Any) -> Any:
    import numpy as np
    from scipy.spatial import ConvexHull

    h = 20.0
    corners = np.array([[x, y, z, 1] for x in (-h, h) for y in (-h, h) for z in (-h, h)])
    pts = (np.asarray(m) @ corners.T).T[:, [0, 2]]
    return pts[ConvexHull(pts).vertices]


def _side_views(plt: Any, trials_by_scene: dict[str, list[Any]], out: Path) -> Path:
    """Fig. 3 of the paper, qualitatively: the first trial of each scene type seen from the
    side (x-z), truth, perception and the simulator's settled poses."""
    from matplotlib.patches import Polygon

    scenes = list(trials_by_scene)
    fig, axes = plt.subplots(1, len(scenes), figsize=(5 * len(scenes), 3.6), squeeze=False)
    styles = {
        "truth": dict(fc="0.85", ec="0.4", lw=1),
        "perceived": dict(fc="none", ec="tab:red", lw=1.5, ls="--"),
        "settled": dict(fc="none", ec="tab:blue", lw=1.5),
    }
    for ax, scene in zip(axes[0], scenes, strict=True):
        t = trials_by_scene[scene][0]
        # the side view of the cubes in one slab of y (those of the first cube: a pair, a
        # tower), so cubes at other depths do not overlap them; the window fits them all
        y0 = float(t.poses["truth"][0][1][3])
        keep = [i for i, m in enumerate(t.poses["truth"]) if abs(float(m[1][3]) - y0) < 40.0]
        xs: list[float] = []
        for kind, style in styles.items():
            for n, i in enumerate(keep):
                pts = _silhouette(t.poses[kind][i])
                xs += [float(pts[:, 0].min()), float(pts[:, 0].max())]
                ax.add_patch(Polygon(pts, closed=True, label=kind if n == 0 else None, **style))
        ax.axhline(0, color="k", lw=1)
        lo, hi = min(xs) - 30, max(xs) + 30
        ax.set_xlim(lo, hi)
        zs = [float(m[2][3]) for k in styles for m in t.poses[k]]
        ax.set_ylim(-10, max(130.0, max(zs) + 40))
        ax.set_aspect("equal")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("z (mm)")
        ax.set_title(f"{scene}, seed {t.seed}: the cubes within 40 mm of y = {y0:.0f}", fontsize=9)
    axes[0][0].legend(loc="upper left", fontsize=8)
    return _save(plt, fig, out / "perception_scenes.png")


def grasp_plots(trials: list[Any], out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grasps = [t for t in trials if t.kind == "grasp"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    on = [t.onset_s - t.truth_onset_s for t in grasps if t.onset_s is not None]
    rel = [t.release_s - t.truth_release_s for t in grasps if t.release_s is not None]
    axes[0].hist(on, bins=15, color="tab:blue")
    axes[0].set_title("grasp onset latency (s)")
    axes[0].set_xlabel("detected - true onset (s)")
    axes[0].set_ylabel("trials")
    axes[1].hist(rel, bins=15, color="tab:orange")
    axes[1].set_title("release latency (s)")
    axes[1].set_xlabel("detected - true release (s)")
    axes[1].set_ylabel("trials")
    axes[2].boxplot(
        [
            [t.carried_error_median_mm for t in grasps if t.carried_error_median_mm],
            [t.placed_error_mm for t in grasps],
        ],
        tick_labels=["carried (median)", "placed"],
    )
    axes[2].set_title("belief error of the cube (mm)")
    axes[2].set_ylabel("mm")
    return _save(plt, fig, out / "grasp.png")


def calibration_plots(cells: dict[str, list[Any]], out: Path) -> list[Path]:
    """Fig. 5 (the cost against function evaluations: median and IQR over trials, best so far)
    with the true hand-eye error beside it, and Fig. 6 (the recovered x, y, z, roll, pitch,
    yaw), one row per cell."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    paths = []
    names = list(cells)
    fig, axes = plt.subplots(len(names), 2, figsize=(11, 3.2 * len(names)), squeeze=False)
    for row, name in zip(axes, names, strict=True):
        trials = cells[name]
        n = max(len(t.curve) for t in trials)
        curves = np.array([t.curve + [t.curve[-1]] * (n - len(t.curve)) for t in trials])
        q1, med, q3 = np.percentile(curves, [25, 50, 75], axis=0)
        x = np.arange(1, n + 1)
        row[0].fill_between(x, q1, q3, alpha=0.3, color="tab:blue", label="IQR")
        row[0].plot(x, med, color="tab:blue", label="median")
        row[0].axhline(
            float(np.median([t.cost_true for t in trials])),
            color="k",
            ls="--",
            lw=1,
            label="cost at the true X (median)",
        )
        row[0].set_yscale("log")
        row[0].set_xlabel("function evaluations")
        row[0].set_ylabel("cost (best so far)")
        row[0].set_title(f"{name}: cost")
        row[0].legend(fontsize=7)
        row[1].scatter([t.error_mm for t in trials], [t.error_deg for t in trials], s=12)
        row[1].axvline(10, color="tab:red", lw=0.8)
        row[1].axhline(1, color="tab:red", lw=0.8)
        row[1].set_xscale("symlog", linthresh=1)
        row[1].set_xlabel("true camera error (mm)")
        row[1].set_ylabel("true camera error (deg)")
        row[1].set_title(f"{name}: recovered X against the truth")
    paths.append(_save(plt, fig, out / "calibration_cost.png"))
    labels = ["x (mm)", "y (mm)", "z (mm)", "roll (deg)", "pitch (deg)", "yaw (deg)"]
    truth = [17.0, 107.0, -150.0, 0.0, 0.0, 0.0]
    fig, axes = plt.subplots(len(names), 6, figsize=(16, 2.6 * len(names)), squeeze=False)
    for row, name in zip(axes, names, strict=True):
        rec = np.array([t.recovered for t in cells[name]])
        rec[:, 3:] = np.degrees(rec[:, 3:])
        for k, ax in enumerate(row):
            ax.hist(rec[:, k], bins=15, color="tab:green")
            ax.axvline(truth[k], color="k", ls="--", lw=1)
            ax.set_title(f"{name}: {labels[k]}", fontsize=8)
            ax.set_ylabel("trials", fontsize=8)
    paths.append(_save(plt, fig, out / "calibration_recovered.png"))
    return paths


def occlusion_plots(trials: list[Any], out: Path) -> Path:
    """The first trial's hidden cube, truth against belief (x along the push, and height),
    with the swap ends and the falls; the fall latencies and hidden-cube errors of all."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 3.8))
    t = trials[0]
    dt = t.params["tick_s"]
    for key, style in (
        ("truth", dict(color="k", lw=1.5)),
        ("belief", dict(color="tab:blue", ls="--")),
    ):
        pts = [(i * dt, v) for i, v in enumerate(t.track.get(key, [])) if v]
        if pts:
            axes[0].plot([a for a, _ in pts], [v[0] for _, v in pts], label=f"{key} x", **style)
            axes[0].plot(
                [a for a, _ in pts], [v[2] for _, v in pts], label=f"{key} z", alpha=0.6, **style
            )
    for k in t.swap_ends:
        axes[0].axvline(k * dt, color="tab:green", lw=0.8)
    axes[0].set_ylim(-300, 1000)
    axes[0].set_xlabel("simulated time (s); green: swap ends")
    axes[0].set_ylabel("mm")
    axes[0].set_title(f"seed {t.seed}: the hidden cube, truth vs belief")
    axes[0].legend(fontsize=7)
    normal = [x for x in trials if not x.params["remove_cube"]]
    lat = [
        x.belief_fall_tick - x.truth_fall_tick
        for x in normal
        if x.belief_fall_tick is not None and x.truth_fall_tick is not None
    ]
    axes[1].hist(lat, bins=range(-5, 7), color="tab:orange", align="left")
    axes[1].set_title("fall detected: belief - truth (ticks of 50 ms)")
    axes[1].set_xlabel("ticks")
    axes[1].set_ylabel("trials")
    if not lat:
        pushed = any(x.params.get("ending", "push") == "push" for x in normal)
        why = "no fall in these trials" if pushed else "box A is lifted, not pushed: no fall"
        axes[1].text(0.5, 0.5, why, ha="center", va="center", transform=axes[1].transAxes)
    errs = [e for x in normal for e in x.hidden_error_mm]  # (the controls have no cube)
    axes[2].hist(errs, bins=20, color="tab:purple")
    axes[2].set_title("hidden cube at the swap ends: belief error (mm)")
    axes[2].set_xlabel("mm (normal trials, not the controls)")
    axes[2].set_ylabel("swap ends")
    return _save(plt, fig, out / "occlusion.png")
