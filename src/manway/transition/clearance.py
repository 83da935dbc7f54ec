"""Collision avoidance of the transition problem: the body as spheres and capsules, the trays as
slabs.

The paper's psi_inq(x_q) >= 0. In the manway frame (see :mod:`manway.transition.poses`) the upper
tray around the hole is two half-infinite slabs seen from the side, N = {x <= -d_w/2} and
F = {x >= d_w/2}, both -t <= z <= 0; their edges are lines along y, as long as the hole is wide.
The lower tray is the half-space z <= -d_L. The robot is covered by

- spheres (centre = a point of a frame, radius r): trunk corners (r = 0), hip and thigh
  housings, knees, feet, arm joints, roller;
- capsules (segment between two frame points, radius r): trunk (along its x axis), thighs,
  calves, arm links.

Rows of psi_inq (each must be >= 0; all distances in m):

- ``slab``: signed distance of every sphere centre to the plate, min(d_N, d_F), minus r and the
  clearance (the min only has a kink where both distances are equal, at the hole's mid-plane,
  far from either plate);
- ``edge``: distance, in the x-z plane, of each edge's end face to every capsule's segment,
  minus r and the clearance; the end face (a vertical segment t long) is covered by a circle of
  radius t/2 at its middle. This keeps an edge from cutting into a link whose end points are both
  outside the plate;
- ``floor``: height of every sphere above the lower tray, minus r and the clearance;
- ``ceiling`` (below the column's top only): depth of every sphere and of both ends of every
  capsule under the tray above, minus r and the clearance (the plate is a plane, so a capsule is
  nearest it at an end);
- ``side``: (d_h/2 - r - clearance)^2 - y^2 for the legs' outer spheres, so the side edges of
  the hole, which run along x, are never touched (the robot crosses the hole head first);
- ``self``: arm spheres outside the trunk box and away from the front legs' capsules, and each
  leg's knee and foot away from the legs at the other end of the same side;
- ``cross``: a segment whose ends are on opposite sides of the plate's mid-plane must cross it
  inside the hole, shrunk by r and the clearance. With a, b the ends' heights over the
  mid-plane and x_lo the shrunk near edge, the crossing abscissa x_c satisfies
  (|a| + |b|) (x_c - x_lo) = |b| (x_A - x_lo) + |a| (x_B - x_lo) =: C, and the row is
  max(a b, C) >= 0 (likewise for the far edge): vacuous when a b > 0, C >= 0 when the segment
  straddles; the max only has a kink away from the constraint's boundary. Rows: every capsule
  at its knot, and the path of the feet, knees and arm end between consecutive knots (so no
  point can tunnel through the plate from one knot to the next).

A sphere that is a contact (a foot, the roller) is excluded from ``slab``/``floor``/``side``
on the knots where it is in stance: its position is fixed by the contact constraint there.

The distance functions are continuous and piecewise smooth (the square roots are regularised by
1e-12 m^2), which IPOPT handles; the plan is afterwards checked against MuJoCo's own collision
detection (:func:`mujoco_collisions`).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import mujoco
import numpy as np

from manway.robot import RobotModel
from manway.robot.names import CONTACT_POINTS, FEET, ROLLER
from manway.transition.poses import TransitionGeometry
from manway.transition.symbolic import Expr, SymbolicRobot
from manway.world import ColumnConfig

__all__ = [
    "BodyModel",
    "Capsule",
    "ClearanceRow",
    "Sphere",
    "clearance_rows",
    "crossing_rows",
    "mujoco_collisions",
    "swept_rows",
]

_EPS2 = 1e-12

#: Trunk box half-extents, m (the URDF's trunk collision box).
_TRUNK_HALF = (0.1335, 0.097, 0.057)


@dataclass(frozen=True)
class Sphere:
    """A ball on the robot: centre at ``offset`` in frame ``frame``, radius ``radius`` (m).
    ``contact`` names the contact it is, if any (``FR`` ... ``roller``)."""

    name: str
    frame: str
    offset: tuple[float, float, float]
    radius: float
    contact: str | None = None


@dataclass(frozen=True)
class Capsule:
    """A segment between two frame points with a radius (m)."""

    name: str
    frame_a: str
    offset_a: tuple[float, float, float]
    frame_b: str
    offset_b: tuple[float, float, float]
    radius: float


@dataclass(frozen=True)
class ClearanceRow:
    """What one row of psi_inq measures: ``kind`` (slab/edge/floor/ceiling/side/cross/self), the
    body part, the obstacle, and the contact whose stance switches the row off (or None)."""

    kind: str
    part: str
    obstacle: str
    contact: str | None


@dataclass(frozen=True)
class BodyModel:
    """The robot's collision proxies: ``side_spheres`` get a ``side`` row, ``arm_leg_spheres``
    are kept away from the front legs."""

    spheres: tuple[Sphere, ...]
    capsules: tuple[Capsule, ...]
    arm_spheres: tuple[str, ...]
    side_spheres: tuple[str, ...]
    arm_leg_spheres: tuple[str, ...]
    swept_spheres: tuple[str, ...] = ()
    trunk_half: tuple[float, float, float] = _TRUNK_HALF

    @classmethod
    def default(
        cls,
        foot_radius: float,
        roller_radius: float,
        extend_max: float = 0.15,
    ) -> BodyModel:
        """Proxies of the A1 + roller arm, sized from the MJCF's collision geometry."""
        hx, hy, hz = _TRUNK_HALF
        spheres = [
            Sphere(f"trunk_corner{i}", "trunk", (sx * hx, sy * hy, sz * hz), 0.0)
            for i, (sx, sy, sz) in enumerate(
                (sx, sy, sz) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)
            )
        ]
        capsules = [Capsule("trunk", "trunk", (-(hx - hz), 0, 0), "trunk", (hx - hz, 0, 0), hz)]
        for leg in FEET:
            spheres += [
                Sphere(f"{leg}_hip", f"{leg}_hip", (0, 0, 0), 0.046),
                Sphere(f"{leg}_thigh", f"{leg}_thigh", (0, 0, 0), 0.041),
                Sphere(f"{leg}_knee", f"{leg}_calf", (0, 0, 0), 0.02),
                Sphere(f"{leg}_foot", f"{leg}_foot_site", (0, 0, 0), foot_radius, leg),
            ]
            capsules += [
                Capsule(f"{leg}_thigh", f"{leg}_thigh", (0, 0, 0), f"{leg}_calf", (0, 0, 0), 0.02),
                Capsule(
                    f"{leg}_calf", f"{leg}_calf", (0, 0, 0), f"{leg}_foot_site", (0, 0, 0), 0.012
                ),
            ]
        arm = [
            Sphere("arm_mount", "arm_base", (0, 0, 0), 0.03),
            Sphere("arm_upper_mid", "arm_upper", (0.11, 0, 0), 0.02),
            Sphere("arm_elbow", "arm_fore", (0, 0, 0), 0.02),
            Sphere("arm_fore_mid", "arm_fore", (0.10, 0, 0), 0.02),
            Sphere("arm_wrist", "arm_hand", (0, 0, 0), 0.02),
            Sphere("arm_extender", "arm_extender", (0, 0, 0), 0.012),
            Sphere("arm_tube_end", "arm_extender", (-extend_max + 0.02, 0, 0), 0.012),
            Sphere("roller", "roller_site", (0, 0, 0), roller_radius, ROLLER),
        ]
        spheres += arm
        capsules += [
            Capsule("arm_upper", "arm_upper", (0, 0, 0), "arm_fore", (0, 0, 0), 0.02),
            Capsule("arm_fore", "arm_fore", (0, 0, 0), "arm_hand", (0, 0, 0), 0.02),
            Capsule("arm_hand", "arm_hand", (0, 0, 0), "roller_site", (0, 0, 0), 0.02),
            # The lead-screw tube is rigid with the hand: retracted, it sticks out behind the
            # wrist along the hand's axis whenever the wrist is bent.
            Capsule(
                "arm_tube",
                "arm_extender",
                (-extend_max + 0.02, 0, 0),
                "arm_extender",
                (0, 0, 0),
                0.012,
            ),
        ]
        side = tuple(f"{leg}_{part}" for leg in FEET for part in ("thigh", "knee", "foot"))
        return cls(
            spheres=tuple(spheres),
            capsules=tuple(capsules),
            arm_spheres=tuple(s.name for s in arm),
            side_spheres=side,
            arm_leg_spheres=("arm_elbow", "arm_wrist", "arm_extender", "arm_tube_end", "roller"),
            swept_spheres=tuple(f"{leg}_{part}" for leg in FEET for part in ("knee", "foot"))
            + ("arm_wrist", "roller"),
        )


def _soft_norm(v: Expr) -> Expr:
    return ca.sqrt(ca.dot(v, v) + _EPS2)


def slab_sdf(x: Expr, z: Expr, edge_x: float, side: float, thickness: float) -> Expr:
    """Signed distance (x-z plane) to the slab {side * (x - edge_x) <= 0, -t <= z <= 0}.

    side = +1 for the near slab (plate at x <= edge_x), -1 for the far one.
    """
    dx = side * (x - edge_x)
    dz = ca.fmax(z, -thickness - z)
    outside = ca.sqrt(ca.fmax(dx, 0) ** 2 + ca.fmax(dz, 0) ** 2 + _EPS2) - ca.sqrt(_EPS2)
    inside = ca.fmin(ca.fmax(dx, dz), 0)
    return outside + inside


def point_segment_distance(p: Expr, a: Expr, b: Expr) -> Expr:
    """Distance from p to the segment [a, b] (any dimension)."""
    ab = b - a
    t = ca.dot(p - a, ab) / (ca.dot(ab, ab) + _EPS2)
    t = ca.fmin(ca.fmax(t, 0), 1)
    return _soft_norm(p - a - t * ab)


def box_sdf(p: Expr, half: tuple[float, float, float]) -> Expr:
    """Signed distance of p (box frame) to a box of half-extents ``half`` centred at the origin."""
    d = ca.fabs(p) - ca.DM(half)
    outside = ca.sqrt(ca.sumsqr(ca.fmax(d, 0)) + _EPS2) - ca.sqrt(_EPS2)
    inside = ca.fmin(ca.mmax(d), 0)
    return outside + inside


def crossing_rows(pa: Expr, pb: Expr, geometry: TransitionGeometry, clearance: float) -> list[Expr]:
    """``cross`` rows (near, far) of the segment [pa, pb] (manway frame, x and z used)."""
    z_mid = -0.5 * geometry.thickness_m
    a, b = pa[2] - z_mid, pb[2] - z_mid
    abs_a, abs_b = ca.sqrt(a * a + _EPS2), ca.sqrt(b * b + _EPS2)
    x_lo = geometry.near_x + clearance
    x_hi = geometry.far_x - clearance
    c_near = abs_b * (pa[0] - x_lo) + abs_a * (pb[0] - x_lo)
    c_far = abs_b * (x_hi - pa[0]) + abs_a * (x_hi - pb[0])
    return [ca.fmax(a * b, c_near), ca.fmax(a * b, c_far)]


def swept_rows(
    sym: SymbolicRobot,
    robot: RobotModel,
    body: BodyModel,
    geometry: TransitionGeometry,
    q0: Expr,
    q1: Expr,
    env_clearance: float,
) -> tuple[Expr, list[ClearanceRow]]:
    """``cross`` rows of the straight path of ``body.swept_spheres`` from q0 to q1."""
    model = robot.model
    r_w = ca.DM(geometry.world_rotation())
    o_w = ca.DM(geometry.world_origin())
    by_name = {s.name: s for s in body.spheres}
    pl0, pl1 = sym.joint_placements(q0), sym.joint_placements(q1)
    rows, info = [], []
    for name in body.swept_spheres:
        s = by_name[name]
        fid = model.getFrameId(s.frame)
        p0 = r_w.T @ (sym.frame_position(pl0, fid, s.offset) - o_w)
        p1 = r_w.T @ (sym.frame_position(pl1, fid, s.offset) - o_w)
        rows += crossing_rows(p0, p1, geometry, s.radius + env_clearance)
        info += [
            ClearanceRow("cross", f"{name}_path", "near_edge", None),
            ClearanceRow("cross", f"{name}_path", "far_edge", None),
        ]
    return ca.vertcat(*rows), info


def clearance_rows(
    sym: SymbolicRobot,
    robot: RobotModel,
    body: BodyModel,
    geometry: TransitionGeometry,
    q: Expr,
    env_clearance: float,
    self_clearance: float,
) -> tuple[Expr, list[ClearanceRow]]:
    """psi_inq(q) (every entry must be >= 0) and the description of each row."""
    model = robot.model
    placements = sym.joint_placements(q)
    r_w = ca.DM(geometry.world_rotation())
    o_w = ca.DM(geometry.world_origin())

    def world(frame: str, offset: tuple[float, float, float]) -> Expr:
        return sym.frame_position(placements, model.getFrameId(frame), offset)

    def local(p_world: Expr) -> Expr:
        return r_w.T @ (p_world - o_w)

    centres = {s.name: local(world(s.frame, s.offset)) for s in body.spheres}
    segs = {
        c.name: (local(world(c.frame_a, c.offset_a)), local(world(c.frame_b, c.offset_b)))
        for c in body.capsules
    }
    t = geometry.thickness_m
    slabs = (("near", geometry.near_x, 1.0), ("far", geometry.far_x, -1.0))
    ceiling = geometry.ceiling_z
    rows: list[Expr] = []
    info: list[ClearanceRow] = []
    edges = [(name, ca.DM([x, -0.5 * t])) for name, x, _ in slabs]
    for s in body.spheres:
        c = centres[s.name]
        margin = 0.0 if s.contact is not None else env_clearance
        d = ca.fmin(*[slab_sdf(c[0], c[2], edge_x, side, t) for _, edge_x, side in slabs])
        rows.append(d - s.radius - margin)
        info.append(ClearanceRow("slab", s.name, "upper_tray", s.contact))
        rows.append(c[2] - geometry.lower_z - s.radius - margin)
        info.append(ClearanceRow("floor", s.name, "lower_tray", s.contact))
        if ceiling is not None:
            rows.append(ceiling - c[2] - s.radius - env_clearance)
            info.append(ClearanceRow("ceiling", s.name, "tray_above", None))
        if s.name in body.side_spheres:
            y_max = 0.5 * geometry.d_h - s.radius - env_clearance
            rows.append(y_max**2 - c[1] ** 2)
            info.append(ClearanceRow("side", s.name, "side_edges", s.contact))
    for cap in body.capsules:
        a, b = segs[cap.name]
        if ceiling is not None:
            for end, p in (("a", a), ("b", b)):
                rows.append(ceiling - p[2] - cap.radius - env_clearance)
                info.append(ClearanceRow("ceiling", f"{cap.name}_{end}", "tray_above", None))
        for name, centre in edges:
            d = point_segment_distance(centre, ca.vertcat(a[0], a[2]), ca.vertcat(b[0], b[2]))
            rows.append(d - 0.5 * t - cap.radius - env_clearance)
            info.append(ClearanceRow("edge", cap.name, f"{name}_edge", None))
        rows += crossing_rows(a, b, geometry, cap.radius + env_clearance)
        info += [
            ClearanceRow("cross", cap.name, "near_edge", None),
            ClearanceRow("cross", cap.name, "far_edge", None),
        ]
    # Self-collision: arm vs trunk box and front legs; legs vs the other end's legs.
    trunk_id = model.getFrameId("trunk")
    r_t = sym.frame_rotation(placements, trunk_id)
    p_t = sym.frame_position(placements, trunk_id)
    radius = {s.name: s.radius for s in body.spheres}
    world_centre = {s.name: world(s.frame, s.offset) for s in body.spheres}
    world_seg = {
        c.name: (world(c.frame_a, c.offset_a), world(c.frame_b, c.offset_b)) for c in body.capsules
    }
    cap_radius = {c.name: c.radius for c in body.capsules}
    for name in body.arm_spheres:
        if name == "arm_mount":
            continue
        p_box = r_t.T @ (world_centre[name] - p_t)
        rows.append(box_sdf(p_box, body.trunk_half) - radius[name] - self_clearance)
        info.append(ClearanceRow("self", name, "trunk", None))
        if name not in body.arm_leg_spheres:
            continue
        for leg in ("FR", "FL"):
            for part in ("thigh", "calf"):
                a, b = world_seg[f"{leg}_{part}"]
                d = point_segment_distance(world_centre[name], a, b)
                rows.append(d - radius[name] - cap_radius[f"{leg}_{part}"] - self_clearance)
                info.append(ClearanceRow("self", name, f"{leg}_{part}", None))
    for leg, other in (("FR", "RR"), ("FL", "RL"), ("RR", "FR"), ("RL", "FL")):
        for point in ("knee", "foot"):
            for part in ("thigh", "calf"):
                a, b = world_seg[f"{other}_{part}"]
                d = point_segment_distance(world_centre[f"{leg}_{point}"], a, b)
                rows.append(
                    d - radius[f"{leg}_{point}"] - cap_radius[f"{other}_{part}"] - self_clearance
                )
                info.append(ClearanceRow("self", f"{leg}_{point}", f"{other}_{part}", None))
    return ca.vertcat(*rows), info


def mujoco_collisions(
    q: np.ndarray,
    active: np.ndarray,
    column: ColumnConfig = ColumnConfig(),
    tolerance_m: float = 1e-3,
) -> dict:
    """Check configurations against MuJoCo's own collision geometry in the column scene.

    q: (K, nq) Pinocchio configurations; active: (K, 5) contacts allowed to touch a tray on each
    sample (CONTACT_POINTS order; give the stance knots, touch-down and lift-off included). Every
    other contact deeper than ``tolerance_m`` (robot-tray or robot-robot, MuJoCo's pair filters
    applied) is reported.

    Returns:
        ``{"worst_m": largest penetration found (0 if none), "count": colliding samples,
        "pairs": {"geom1/geom2": (penetration m, first sample)}}``.
    """
    from manway.robot.conventions import q_pin_to_mj
    from manway.world import build_scene, robot_body_ids

    model = build_scene(column)
    data = mujoco.MjData(model)
    contact_geoms = {
        name: model.geom(name if name == ROLLER else f"{name}_foot").id for name in CONTACT_POINTS
    }
    robot_bodies = robot_body_ids(model)
    pairs: dict[str, tuple[float, int]] = {}
    samples = set()
    for i, (qi, act) in enumerate(zip(q, active, strict=True)):
        data.qpos[:] = q_pin_to_mj(qi)
        mujoco.mj_fwdPosition(model, data)
        for c in data.contact[: data.ncon]:
            depth = -float(c.dist)
            if depth <= tolerance_m:
                continue
            g1, g2 = int(c.geom1), int(c.geom2)
            robot1 = model.geom_bodyid[g1] in robot_bodies
            robot2 = model.geom_bodyid[g2] in robot_bodies
            if not (robot1 or robot2):
                continue
            expected = [n for n, g in contact_geoms.items() if g in (g1, g2)]
            if expected and not (robot1 and robot2) and act[CONTACT_POINTS.index(expected[0])]:
                continue
            key = f"{model.geom(g1).name}/{model.geom(g2).name}"
            if key not in pairs or depth > pairs[key][0]:
                pairs[key] = (depth, pairs.get(key, (0.0, i))[1] if key in pairs else i)
            samples.add(i)
    worst = max((d for d, _ in pairs.values()), default=0.0)
    return {"worst_m": worst, "count": len(samples), "pairs": pairs}
