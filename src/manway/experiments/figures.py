"""Figures of the experiments, in the layout of the paper's figures, typed against their runs."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.patches import Ellipse, Polygon  # noqa: E402

from manway.robot import FEET, RobotModel  # noqa: E402

if TYPE_CHECKING:
    from manway.experiments.approach_run import ApproachRun
    from manway.experiments.transition import TransitionRun
    from manway.safety.barrier import EllipseBarrier
    from manway.sim.run_log import RunLog
    from manway.world import ColumnConfig

__all__ = ["plot_column_path", "plot_fig6", "plot_fig8"]

_GAIT_COLOURS = {"trot": "tab:blue", "crawl": "tab:red"}


def _ellipse_patch(barrier: EllipseBarrier, **kwargs: Any) -> Ellipse:
    # The barrier's A has eigenvalues 1/a^2, 1/b^2; its first eigenvector gives the a axis.
    values, vectors = np.linalg.eigh(barrier.A)
    axes = 1.0 / np.sqrt(values)
    angle = np.degrees(np.arctan2(vectors[1, 0], vectors[0, 0]))
    x, y = barrier.center
    return Ellipse(
        (float(x), float(y)), 2 * axes[0], 2 * axes[1], angle=angle, fill=False, **kwargs
    )


def plot_fig8(run: ApproachRun, path: Path) -> None:
    """(a) leg joint positions over time with re-planned swings marked, (b) planned vs
    re-planned footholds and the manway, (c) base path coloured by gait with the paper's
    h_path, the ellipse the filter enforces, and h_gait."""
    t, q = np.asarray(run.scorer.t), np.asarray(run.scorer.q)
    crawl = run.scorer.records["crawl"]
    touchdowns = run.scorer.touchdowns
    replans = run.replanner.records if run.replanner is not None else []
    mission = run.mission
    fig = plt.figure(figsize=(13, 8))
    grid = fig.add_gridspec(2, 2, height_ratios=[1, 1.3])
    ax_a = fig.add_subplot(grid[0, :])
    for i, leg in enumerate(FEET):
        for j, part in enumerate(("hip", "thigh", "calf")):
            ax_a.plot(
                t,
                q[:, 7 + 3 * i + j],
                lw=0.8,
                label=f"{leg} {part}",
                ls="-" if leg.endswith("L") else "--",
            )
    for r in replans:
        ax_a.axvspan(r.t_s, r.t_s + 0.2, color="tab:blue", alpha=0.15, lw=0)
    ax_a.set_xlabel("t (s)")
    ax_a.set_ylabel("joint position (rad)")
    ax_a.set_title("(a) leg joints (solid: left, dashed: right); shaded: re-planned swings")
    ax_a.legend(ncol=6, fontsize=7, loc="upper right")

    ax_b = fig.add_subplot(grid[1, 0])
    ax_b.add_patch(
        Polygon(mission.manway.vertices(), closed=True, color="gold", alpha=0.5, label="manway")
    )
    if touchdowns:
        td = np.array([p for _, _, p in touchdowns])
        ax_b.plot(td[:, 0], td[:, 1], ".", color="0.5", ms=4, label="actual touchdowns")
    if replans:
        planned = np.array([r.planned_xy for r in replans])
        safe = np.array([r.safe_xy for r in replans])
        ax_b.plot(planned[:, 0], planned[:, 1], "x", color="tab:red", label="planned")
        ax_b.plot(safe[:, 0], safe[:, 1], "o", mfc="none", color="tab:green", label="re-planned")
        for p0, p1 in zip(planned, safe, strict=True):
            ax_b.annotate("", p1, p0, arrowprops={"arrowstyle": "->", "color": "0.4", "lw": 0.6})
    ax_b.set_aspect("equal")
    ax_b.set_xlabel("x (m)")
    ax_b.set_ylabel("y (m)")
    ax_b.set_title("(b) footholds")
    ax_b.legend(fontsize=8, loc="upper left")

    ax_c = fig.add_subplot(grid[1, 1])
    ax_c.add_patch(Polygon(mission.manway.vertices(), closed=True, color="gold", alpha=0.5))
    ax_c.add_patch(_ellipse_patch(mission.h_path, color="tab:blue", label="h_path = 0"))
    ax_c.add_patch(
        _ellipse_patch(mission.enforced, color="tab:green", ls=":", label="enforced h_path = 0")
    )
    ax_c.add_patch(_ellipse_patch(mission.h_gait, color="tab:red", ls="--", label="h_gait = 0"))
    xy = q[:, 0:2]
    colours = [_GAIT_COLOURS["crawl" if c else "trot"] for c in crawl[1:]]
    ax_c.add_collection(
        LineCollection(list(np.stack([xy[:-1], xy[1:]], axis=1)), colors=colours, lw=2)
    )
    ax_c.plot(*mission.intermediate_world, "s", color="k", label="intermediate")
    ax_c.plot(*mission.goal_world, "*", color="k", ms=12, label="goal")
    for gait, colour in _GAIT_COLOURS.items():
        ax_c.plot([], [], color=colour, lw=2, label=gait)
    ax_c.set_aspect("equal")
    ax_c.autoscale_view()
    lo = np.minimum(xy.min(axis=0), mission.manway.center_array - 0.9) - 0.05
    hi = np.maximum(xy.max(axis=0), mission.manway.center_array + 0.9) + 0.05
    ax_c.set_xlim(lo[0], hi[0])
    ax_c.set_ylim(lo[1], hi[1])
    ax_c.set_xlabel("x (m)")
    ax_c.set_ylabel("y (m)")
    ax_c.set_title("(c) base path, coloured by gait")
    ax_c.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_fig6(result: TransitionRun, robot: RobotModel, path: Path) -> None:
    """The paper's Fig. 6 for a tracked transition: joint positions of the left legs, the right
    legs and the arm over time, measured (solid) and planned at the tracked sample (dashed),
    with the plan's phases shaded and the plan clock's waits for touch-downs darker."""
    a = result.log.arrays()
    plan = result.plan
    t, q, idx = a["t"], a["q"], a["index"]
    q_plan = plan.q[idx]
    names = robot.actuated_joints
    iq = robot.actuated_q_index
    groups = (
        ("left legs (FL, RL)", [k for k, n in enumerate(names) if n[:2] in ("FL", "RL")]),
        ("right legs (FR, RR)", [k for k, n in enumerate(names) if n[:2] in ("FR", "RR")]),
        ("arm", [k for k, n in enumerate(names) if n.startswith("arm")]),
    )
    phase_of = np.asarray(plan.phase)[idx]
    phase_names = [p["name"] for p in plan.metadata["phases"]]
    colours = {"a": "0.92", "r": "#d9e8f5", "f": "#f5e3d9"}
    fig, axes = plt.subplots(3, 1, figsize=(11, 9), sharex=True)
    for ax, (title, joints) in zip(axes, groups, strict=True):
        starts = np.flatnonzero(np.diff(phase_of, prepend=-1))
        for k, s in enumerate(starts):
            end = t[starts[k + 1]] if k + 1 < starts.size else t[-1]
            kind = phase_names[int(phase_of[s])]
            ax.axvspan(t[s], end, color=colours.get(kind, "0.9"), lw=0)
            ax.text(
                0.5 * (t[s] + end),
                0.97,
                kind,
                transform=ax.get_xaxis_transform(),
                ha="center",
                va="top",
                fontsize=9,
            )
        waiting = a["waiting"]
        if waiting.any():
            ax.fill_between(
                t, 0, 1, where=waiting, transform=ax.get_xaxis_transform(), color="0.3", alpha=0.3
            )
        for n, k in enumerate(joints):
            colour = f"C{n % 10}"
            label = names[k].replace("_joint", "")
            ax.plot(t, q[:, iq[k]], color=colour, lw=1.0, label=label)
            ax.plot(t, q_plan[:, iq[k]], color=colour, lw=0.8, ls="--")
        ax.set_ylabel("rad (extender: m)" if title == "arm" else "rad")
        ax.set_title(title, loc="left", fontsize=10)
        ax.legend(ncol=6, fontsize=7, loc="lower left")
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(
        f"Transition {plan.direction}: measured (solid), planned (dashed); "
        "shaded: phases (a all feet, r rear, f front); dark: waiting for touch-down",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_column_path(
    log: RunLog, column: ColumnConfig, inspections: list[dict[str, Any]], path: Path
) -> None:
    """The column mission's path: (a) the side view (x, z) with the trays and their manways
    cut out, (b) the top view (x, y) with each tray's manway, the path coloured by the tray
    walked on and the inspection points where their images were taken."""
    a = log.arrays()
    q = a["q"]
    fig, (side, top) = plt.subplots(1, 2, figsize=(13, 5.5))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    r, (cx, cy) = column.column_radius_m, column.column_center_m
    for k, tray in enumerate(column.trays):
        z = column.tray_top_z(k)
        colour = colours[k % len(colours)]
        lo, hi = cx - r, cx + r
        if tray.manway is None:
            side.plot([lo, hi], [z, z], color=colour, lw=3)
        else:
            xs = tray.manway.vertices()[:, 0]
            side.plot([lo, xs.min()], [z, z], color=colour, lw=3)
            side.plot([xs.max(), hi], [z, z], color=colour, lw=3, label=f"tray {k}")
            outline = np.vstack([tray.manway.vertices(), tray.manway.vertices()[:1]])
            top.plot(outline[:, 0], outline[:, 1], color=colour, lw=2, label=f"manway {k}")
    # The tray each frame walks on: the highest tray surface below the base.
    levels = np.array([column.tray_top_z(k) for k in range(len(column.trays))])
    on = np.argmax(levels[None, :] <= q[:, 2:3] - 0.05, axis=1)
    side.plot(q[:, 0], q[:, 2], color="k", lw=1, label="base (true)")
    for k in np.unique(on):
        mask = on == k
        top.plot(q[mask, 0], q[mask, 1], ".", ms=1, color=colours[int(k) % len(colours)])
    for shot in inspections:
        top.plot(*shot["position_m"], "k*", ms=10)
        top.annotate(f"tray {shot['tray']} {shot['name']}", shot["position_m"], fontsize=7)
    circle = np.linspace(0.0, 2.0 * np.pi, 181)
    top.plot(cx + r * np.cos(circle), cy + r * np.sin(circle), color="0.5", lw=1)
    side.set(xlabel="x (m)", ylabel="z (m)", title="(a) side view")
    top.set(xlabel="x (m)", ylabel="y (m)", title="(b) top view, path by tray", aspect="equal")
    side.legend(fontsize=7, loc="upper right")
    top.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
