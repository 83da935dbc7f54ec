"""The quasi-static crawl Xi_static(H, vx, vy, wz): one leg at a time, FL, RR, FR, RL.

The paper's phases w_FL, w_BR, w_FR, w_BL are the steps of the legs FL, RR, FR, RL here (B = back =
rear). Each step of duration T_step = T_shift + T_swing is

1. a body shift (all four feet down, T_shift): the base moves on a quintic, from its current
   position, velocity and acceleration to rest at a waypoint whose centre of mass (CoM) lies in
   the support triangle of the other three feet, at least ``margin_m`` inside every edge;
2. the swing of that leg (T_swing): the base and the other three feet stay still, the leg
   follows a :class:`SwingTrajectory` to its foothold, then touches down.

So at most one foot is ever in the air, and while it is the CoM's ground projection stays inside
the other three feet's triangle with the margin (the base does not move during a swing).

The CoM is approximated by the base position plus a constant offset in the body frame,
``com_offset_body_m``: the default is the whole robot's CoM (with the arm stowed) in the standing
pose, 5 mm behind and 1.5 mm left of the trunk origin; leg motions move it by a few mm. A crawl
built for another arm pose adds that pose's shift of the CoM
(:data:`~manway.robot.description.ARM_POSE_COM_SHIFT_BODY_M`: the low arm, 18 mm forward).

Progress: a nominal base integrates the (limited) command at constant velocity; each step's
waypoint is the nominal base at the end of the step, moved (as little as possible) into the
shrunken support triangle. Footholds follow the nominal base: the Raibert point for the
foot's next stance (gain 0: a quasi-static gait has no velocity to correct). A crawl cycle of four
steps thus advances the base by v * 4 T_step and each foot by the same stride.

Standing: at a zero command, a leg whose next foothold (as planned, before the re-planner) is
within ``stand_tolerance_m`` of its last one has nowhere to go. Once no leg has, the crawl stops
stepping and *stands*: all four feet down, the base shifted to the nominal base (if its CoM is
``margin_m`` inside the four feet; else as little as possible into one of their triangles) and
held there at rest. Stepping in place would instead keep swaying the base into each triangle.
The phase is ``shift_stand`` while the base moves there and ``stand`` once it is at rest on it:
only then is the crawl at rest where it will stay (between two steps its base also stops, but
swayed into the next triangle). A stand that stays settled keeps its shift. A new re-planner
hook, a restart or a non-zero command makes every leg step again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from manway.errors import CommandError, ConfigError
from manway.locomotion.footholds import (
    RaibertConfig,
    ReplanFn,
    TouchdownRecord,
    apply_replan,
    predict_base_xy,
    raibert_foothold,
    rotation_2d,
)
from manway.locomotion.leg_ik import LegGeometry
from manway.locomotion.reference import (
    Command,
    GaitReference,
    arm_pose_q,
    as_contact,
    as_foot_positions,
)
from manway.locomotion.swing import Quintic, SwingTrajectory
from manway.locomotion.touchdown import (
    GroundSearch,
    TouchdownConfig,
    early_stance,
    early_touchdown,
    late_stance,
    search_down,
)
from manway.polygon import convex_hull_ccw, ray_exit, support_margin
from manway.robot.conventions import wrap_angle
from manway.robot.description import ARM_POSE_COM_SHIFT_BODY_M
from manway.robot.names import FEET
from manway.types import RobotState
from manway.validation import finite_array, nonnegative, positive

__all__ = ["CRAWL_ORDER", "Crawl", "CrawlConfig", "turn_rate_limit_radps"]

#: Swing order of the crawl (the paper's w_FL -> w_BR -> w_FR -> w_BL).
CRAWL_ORDER: tuple[str, ...] = ("FL", "RR", "FR", "RL")


@dataclass(frozen=True)
class CrawlConfig:
    """Crawl configuration (SI units).

    shift_duration_s: T_shift, the shortest body shift before each swing, s. A longer shift
        is taken when the base must move far (see max_shift_acceleration_mps2).
    max_lead_m: how far the nominal (commanded) base may run ahead of the base the support
        triangle allows, m.
    zmp_margin_m: least distance of the ZMP inside the four feet's polygon during a shift, m.
        A rest-to-rest quintic over d metres peaks at a = 5.77 d / T^2, and while decelerating
        at a the ZMP runs a H / g ahead of the CoM; with m the distance from the CoM target to the
        four feet's polygon along the shift's direction,
        T_shift = max(shift_duration_s, sqrt(5.77 d H / (g (m - zmp_margin)))).
        Normal steps keep the nominal T_shift; a long shift towards nearby feet (a foothold
        held back by the manway, say) is slowed down instead of tipping the robot over them.
    swing_duration_s: T_swing, one leg's swing, s.
    swing_height_m: swing apex above the higher of lift-off and touchdown, m.
    margin_m: the CoM's least distance inside every edge of the support triangle, m.
    com_offset_body_m: CoM - base position, (x, y) body frame, m, with the arm stowed (the crawl
        adds its arm pose's shift, :class:`Crawl`).
    max_stride_m: longest foot stride per cycle, m: the speed is limited to
        max_stride_m / (4 T_step).
    max_lateral_stride_m: longest sideways stride per cycle, m: the sideways speed is limited
        to max_lateral_stride_m / (4 T_step): a command outside the body-frame ellipse of the two
        speed limits is scaled into it, its direction kept. A foot steps inwards, towards the body's
        middle, by half its stride: past about 0.13 m the thigh strikes the trunk (the hip
        adducted by 0.55 rad) and the feet of a side touch each other, a fall. 0.1 m keeps the
        hip within about 0.2 rad of its neutral, and within 0.4 rad with the body's sway into
        each support triangle on top.
    max_yaw_rate_radps: the commanded yaw rate is clipped to this, rad/s, or to the turn that
        sweeps the feet at the sideways speed limit, if that is less
        (:func:`turn_rate_limit_radps`).
    height_range_m: the commanded height H is clipped to this (min, max), m.
    stand_tolerance_m: at a zero command, a leg whose next foothold is this close to its last
        one does not step; with no leg left to step, the crawl stands (module docstring), m.
    touchdown: what a late or an early detected touchdown does; a late foot holds the next
        step back until it finds the ground (the other three feet carry the robot meanwhile).

    Defaults: T_step = 0.4 + 0.2 s, a 2.4 s cycle, so 0.1 m/s is a 0.24 m stride (the foot
    +-0.11 m about the hip point) and the speed limit 0.125 m/s forward, 0.042 m/s sideways.
    A 0.4 s shift keeps the base's acceleration below ~3 m/s^2 in steady walking, so the ZMP
    (CoM - H/g a) stays some 7 cm inside the four feet's polygon while they are all down; while
    one foot swings the base is at rest and the ZMP is the CoM.
    """

    shift_duration_s: float = 0.4
    zmp_margin_m: float = 0.015
    max_lead_m: float = 0.06
    swing_duration_s: float = 0.2
    swing_height_m: float = 0.06
    margin_m: float = 0.03
    com_offset_body_m: tuple[float, float] = (-0.005, 0.0015)
    max_stride_m: float = 0.3
    max_lateral_stride_m: float = 0.1
    max_yaw_rate_radps: float = 0.3
    height_range_m: tuple[float, float] = (0.20, 0.30)
    stand_tolerance_m: float = 0.01
    touchdown: TouchdownConfig = field(default_factory=TouchdownConfig)

    def __post_init__(self) -> None:
        for name in (
            "shift_duration_s",
            "swing_duration_s",
            "max_stride_m",
            "max_lateral_stride_m",
            "zmp_margin_m",
            "max_lead_m",
        ):
            positive(f"CrawlConfig.{name}", getattr(self, name))
        for name in ("swing_height_m", "margin_m", "max_yaw_rate_radps", "stand_tolerance_m"):
            nonnegative(f"CrawlConfig.{name}", getattr(self, name))
        finite_array("CrawlConfig.com_offset_body_m", self.com_offset_body_m, (2,))
        lo, hi = finite_array("CrawlConfig.height_range_m", self.height_range_m, (2,))
        if not 0.0 < lo <= hi:
            raise ConfigError(
                f"CrawlConfig.height_range_m must be (min, max) with "
                f"0 < min <= max. Got {self.height_range_m!r}"
            )

    @property
    def step_duration_s(self) -> float:
        """T_step = T_shift + T_swing, s."""
        return self.shift_duration_s + self.swing_duration_s

    @property
    def cycle_duration_s(self) -> float:
        """4 T_step, s: every leg steps once."""
        return 4.0 * self.step_duration_s

    @property
    def max_speed_mps(self) -> float:
        """max_stride_m / cycle_duration_s, m/s."""
        return self.max_stride_m / self.cycle_duration_s

    @property
    def max_lateral_speed_mps(self) -> float:
        """max_lateral_stride_m / cycle_duration_s, m/s."""
        return self.max_lateral_stride_m / self.cycle_duration_s


def turn_rate_limit_radps(config: CrawlConfig, geometry: LegGeometry) -> float:
    """The crawl's yaw-rate limit, rad/s: ``config.max_yaw_rate_radps``, or less where a turn in
    place at that rate would sweep a foot faster than the sideways speed limit.

    Turning at w, a foot standing under its hip point r (body frame) sweeps round the base at
    w |r|, for the front and rear feet mostly sideways; held to max_lateral_speed_mps, a turn
    steps a foot under the body no further than the sideways walk at its limit does. At the
    default 0.3 rad/s the rolled-out crawl put a foot 0.16 m inside its neutral point, where the
    thigh meets the trunk (a fall in a turn in place on the top tray, with a payload aboard);
    the limit is 0.19 rad/s."""
    lever = max(float(np.hypot(*geometry.neutral_xy_trunk(foot).tolist())) for foot in FEET)
    return min(config.max_yaw_rate_radps, config.max_lateral_speed_mps / lever)


_GRAVITY = 9.81
#: manway.polygon's collinearity threshold: twice the area over the longest edge squared.
_DEGENERATE_AREA = 1e-12


def _closest_on_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = b - a
    s = float(np.clip((p - a) @ d / (d @ d), 0.0, 1.0))
    return a + s * d


_Point = tuple[float, float]


def _triangle_margin(px: float, py: float, tri: list[_Point]) -> float:
    """:func:`manway.polygon.support_margin` of (px, py) in a non-degenerate triangle, on
    floats: the crawl plans one or two per step, where numpy's overhead on three points costs
    more than the arithmetic."""
    (ax, ay), (bx, by), (cx, cy) = tri
    sign = 1.0 if (bx - ax) * (cy - ay) - (by - ay) * (cx - ax) > 0.0 else -1.0
    margin = math.inf
    for (x0, y0), (x1, y1) in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
        ex, ey = x1 - x0, y1 - y0
        margin = min(margin, sign * (ex * (py - y0) - ey * (px - x0)) / math.hypot(ex, ey))
    return margin


def _degenerate(points: list[_Point]) -> bool:
    """No area, by :mod:`manway.polygon`'s test (twice the area against the longest edge)."""
    (ax, ay), (bx, by), (cx, cy) = points
    longest = max(abs(bx - ax), abs(by - ay), abs(cx - bx), abs(cy - by), abs(ax - cx))
    longest = max(longest, abs(ay - cy))
    area2 = abs((bx - ax) * (cy - ay) - (by - ay) * (cx - ax))
    return longest == 0.0 or area2 <= _DEGENERATE_AREA * longest * longest


def _into_triangle(point: np.ndarray, triangle: np.ndarray, margin: float) -> np.ndarray:
    """The point nearest ``point`` that is at least ``margin`` inside every edge of ``triangle``
    (the triangle shrunk about its incentre); the incentre if the triangle is too small.

    Raises:
        GeometryError: a triangle without area (from :func:`manway.polygon.support_margin`).
    """
    tri = np.asarray(triangle, dtype=float)
    corners: list[_Point] = [(float(x), float(y)) for x, y in tri.tolist()]
    if _degenerate(corners):
        support_margin(point, tri)  # raises, naming the triangle
    (ax, ay), (bx, by), (cx, cy) = corners
    la = math.hypot(bx - cx, by - cy)
    lb = math.hypot(cx - ax, cy - ay)
    lc = math.hypot(ax - bx, ay - by)
    total = la + lb + lc
    ix, iy = (la * ax + lb * bx + lc * cx) / total, (la * ay + lb * by + lc * cy) / total
    inradius = _triangle_margin(ix, iy, corners)
    if inradius <= margin:
        return np.array([ix, iy])
    k = (inradius - margin) / inradius
    shrunk = [(ix + (x - ix) * k, iy + (y - iy) * k) for x, y in corners]
    px, py = np.asarray(point, dtype=float).tolist()
    if _triangle_margin(px, py, shrunk) >= 0.0:
        return np.array([px, py])
    vertices = np.array(shrunk)
    p = np.array([px, py])
    candidates = [_closest_on_segment(p, vertices[i], vertices[(i + 1) % 3]) for i in range(3)]
    return min(candidates, key=lambda c: float(np.linalg.norm(c - p)))


def _ray_exit(point: np.ndarray, direction: np.ndarray, points: np.ndarray) -> float:
    """:func:`manway.polygon.ray_exit` on floats for a few points (the four stance feet, once
    per step): the hull by Andrew's monotone chain instead of Qhull, whose set-up costs more than
    the whole computation here; a hull without area goes to ray_exit, which raises."""
    px, py = np.asarray(point, dtype=float).tolist()
    dx, dy = np.asarray(direction, dtype=float).tolist()
    norm = math.hypot(dx, dy)
    if norm < 1e-9:
        return math.inf
    ux, uy = dx / norm, dy / norm
    pts = sorted(set(map(tuple, np.asarray(points, dtype=float).tolist())))

    def chain(ordered: list) -> list:
        out: list = []
        for q in ordered:
            while len(out) >= 2:
                (ox, oy), (ax, ay) = out[-2], out[-1]
                if (ax - ox) * (q[1] - oy) - (ay - oy) * (q[0] - ox) > 0.0:
                    break
                out.pop()
            out.append(q)
        return out[:-1]

    hull = chain(pts) + chain(pts[::-1])
    if len(hull) < 3:
        return ray_exit(point, direction, points)
    exit_s = math.inf
    for (x0, y0), (x1, y1) in zip(hull, hull[1:] + hull[:1], strict=True):
        ex, ey = x1 - x0, y1 - y0
        length = math.hypot(ex, ey)
        nx, ny = ey / length, -ex / length  # outward, the hull counter-clockwise
        inside = nx * (px - x0) + ny * (py - y0)
        if inside > 0.0:
            return 0.0
        rate = nx * ux + ny * uy
        if rate > 1e-12:
            exit_s = min(exit_s, -inside / rate)
    return exit_s


class Crawl:
    """Quasi-static crawl. Call :meth:`start` once, then :meth:`step` every tick.

    Args:
        config: timing, margin and limits.
        geometry: leg geometry (hip points, foot radius).
        replan: optional foothold re-planner, applied to each touchdown when it is planned.
        arm_pose: the arm's walking pose (a name of
            :data:`~manway.robot.description.ARM_POSES`), whose shift of the CoM is added to
            ``config.com_offset_body_m``.

    Attributes:
        com_offset_body_m: the CoM - base position the crawl plans with, (2,) body frame, m.
        touchdowns: every planned touchdown, planned and re-planned (x, y), in planning order.
        standing: the step under way is a stand (no leg swings).
        max_yaw_rate_radps: the yaw-rate limit it walks with (:func:`turn_rate_limit_radps`).
    """

    name = "crawl"

    def __init__(
        self,
        config: CrawlConfig | None = None,
        geometry: LegGeometry | None = None,
        replan: ReplanFn | None = None,
        arm_pose: str = "stowed",
    ) -> None:
        self.config = config if config is not None else CrawlConfig()
        arm_pose_q(arm_pose, "Crawl.arm_pose")
        self.geometry = geometry if geometry is not None else LegGeometry()
        #: Each leg's last foothold as planned (before the re-planner), world (x, y), m.
        self._last_planned: dict[str, np.ndarray] = {}
        self.replan = replan
        self.touchdowns: list[TouchdownRecord] = []
        self.standing = False
        self._neutral = {foot: self.geometry.neutral_xy_trunk(foot) for foot in FEET}
        self.max_yaw_rate_radps = turn_rate_limit_radps(self.config, self.geometry)
        self.com_offset_body_m = (
            np.asarray(self.config.com_offset_body_m, dtype=float)
            + (ARM_POSE_COM_SHIFT_BODY_M[arm_pose])
        )
        self._raibert = RaibertConfig(gain_s=0.0, max_offset_m=self.config.max_stride_m)
        self._started = False

    @property
    def replan(self) -> ReplanFn | None:
        """The foothold re-planner hook. A new one may place every foot elsewhere, so every leg
        steps again before the crawl stands."""
        return self._replan

    @replan.setter
    def replan(self, replan: ReplanFn | None) -> None:
        self._replan = replan
        self._last_planned.clear()

    def stand_over(self, xy_world_m: np.ndarray, yaw_rad: float) -> None:
        """Make (x, y, yaw) the nominal base from now on: where a zero command makes the crawl
        step about and stand (its CoM ``margin_m`` inside the four feet). For a caller that
        knows where the base must end: the gather puts it on the transition plan's first base,
        where the plan's first footholds are, rather than where the walk before it stopped."""
        if not self._started:
            raise CommandError("the crawl is not running: start it before stand_over")
        self._nominal_xy = np.array(xy_world_m[:2], dtype=float)
        # The nominal heading is continuous (the base's yaw reference is): the nearest turn to
        # the new one, not a wrapped angle a full turn away.
        self._nominal_yaw += wrap_angle(float(yaw_rad) - self._nominal_yaw)

    def start(self, previous: GaitReference) -> None:
        """Take over the base state and the (all in contact) feet of ``previous`` at its time."""
        if not previous.all_in_contact:
            raise CommandError(
                f"the crawl can only start with all feet in contact; "
                f"{previous.swing_feet} are in swing at t = {previous.t}"
            )
        self._t_prev = previous.t
        self._step_start = previous.t
        self._shift_s = self.config.shift_duration_s
        self._ground_z = float(np.mean(previous.foot_position_world[:, 2]))
        self._ground_z -= self.geometry.foot_radius_m
        self._nominal_xy = previous.base_position_world[:2].copy()
        self._nominal_yaw = previous.base_yaw
        self._handover = (
            np.array([*previous.base_position_world, previous.base_yaw]),
            np.array([*previous.base_velocity_world, previous.base_yaw_rate]),
            np.array([*previous.base_acceleration_world, previous.base_yaw_acceleration]),
        )
        self._stance = previous.foot_position_world.copy()
        self._step: int | None = None
        self._shift: Quintic | None = None
        self._swing: SwingTrajectory | None = None
        self._swing_leg = -1
        # The swing curve ended with no contact detected: the leg searches down for the ground.
        self._searching = False
        self._search = GroundSearch(self.config.touchdown, len(FEET))
        self._last_planned.clear()
        self.standing = False
        self._started = True

    def step(
        self,
        t: float,
        command: Command,
        state: RobotState,
        foot_positions_world: np.ndarray,
        contact: np.ndarray | None = None,
    ) -> GaitReference:
        """The crawl reference at time t (s, non-decreasing).

        Args:
            command: the desired Xi(H, vx, vy, wz), limited by the config.
            state: the measured state (unused: the crawl is quasi-static; kept for the
                common gait interface).
            foot_positions_world: measured foot centres (4, 3), world, m. At touchdown a
                foot's stance position is latched at its measured (x, y), on the ground (z one
                foot radius above the gait's ground height).
            contact: detected contacts (4,) bool, FEET order, or None (the schedule alone).
                A contact of the swing leg detected late enough in its swing, the foot low
                enough (:func:`~manway.locomotion.touchdown.early_touchdown`), ends the step at
                once; a leg not detected when its curve ends stays in
                swing, searching straight down
                (:func:`~manway.locomotion.touchdown.search_down`), and the next step waits
                for it. Either way its stance is latched at its measured position, z included,
                and the next step starts then.
        """
        if not self._started:
            raise CommandError("Crawl.step called before Crawl.start")
        dt = t - self._t_prev
        if not (math.isfinite(t) and dt >= 0.0):
            raise CommandError(
                f"time must be finite and non-decreasing: t = {t!r} after {self._t_prev!r}"
            )
        feet_measured = as_foot_positions(foot_positions_world)
        detected = as_contact(contact)
        p = self.config
        cmd = command.limited(
            p.max_speed_mps, self.max_yaw_rate_radps, p.height_range_m, p.max_lateral_speed_mps
        )
        self._t_prev = t
        self._nominal_xy, self._nominal_yaw = predict_base_xy(
            self._nominal_xy, self._nominal_yaw, cmd.velocity_body, cmd.wz, dt
        )

        due = self._step is not None and t - self._step_start >= self._shift_s + p.swing_duration_s
        swing = self._swing
        if self._step is None:
            self._step = 0
            self._plan_step(t, cmd)
        elif (
            swing is not None
            and detected is not None
            and self._searching
            # A foot held at the search's depth has stopped because its reference did.
            and search_down(p.touchdown, t - swing.t_end)[1] < 0.0
            and self._search.blocked(self._swing_leg, t, feet_measured[self._swing_leg, 2])
        ) or (
            swing is not None
            and detected is not None
            and detected[self._swing_leg]
            and (
                self._searching
                or not due
                and early_touchdown(
                    p.touchdown,
                    t,
                    swing.t_start,
                    swing.duration_s,
                    feet_measured[self._swing_leg],
                    swing.end_world,
                )
            )
        ):
            # Touchdown detected before the curve ended, or found by the search after it.
            found = feet_measured[self._swing_leg]
            self._stance[self._swing_leg] = (
                late_stance(p.touchdown, found, swing.end_world)
                if self._searching
                else early_stance(found, swing.end_world)
            )
            self._swing, self._searching = None, False
            self._step_start = t
            self._step += 1
            self._plan_step(t, cmd)
        elif (
            due
            and swing is not None
            and detected is not None
            and not detected[self._swing_leg]
            and t - swing.t_end < p.touchdown.search_timeout_s
        ):
            if not self._searching:
                self._search.begin(self._swing_leg, t, feet_measured[self._swing_leg, 2])
            self._searching = True
        elif self._searching and swing is not None:
            # The search found no ground in time: stance as on the schedule, and step on.
            self._stance[self._swing_leg, :2] = feet_measured[self._swing_leg, :2]
            self._stance[self._swing_leg, 2] = self._ground_z + self.geometry.foot_radius_m
            self._swing, self._searching = None, False
            self._step_start = t
            self._step += 1
            self._plan_step(t, cmd)
        elif due:
            if self._swing is not None:
                self._stance[self._swing_leg, :2] = feet_measured[self._swing_leg, :2]
                self._stance[self._swing_leg, 2] = self._ground_z + self.geometry.foot_radius_m
                self._swing = None
            self._step_start += self._shift_s + p.swing_duration_s
            if not self.standing:
                self._step += 1
                self._plan_step(t, cmd)
            # A stand is re-planned only once it is no longer settled: while it is, its point
            # (the nominal base over the same four feet) has not moved, and it stays at rest.
            elif not self._settled(cmd):
                self._plan_step(t, cmd)
        k = self._step
        u = t - self._step_start
        leg = CRAWL_ORDER[k % len(CRAWL_ORDER)]
        i = FEET.index(leg)

        positions = self._stance.copy()
        velocities = np.zeros((4, 3))
        accelerations = np.zeros((4, 3))
        in_contact = np.ones(4, dtype=bool)
        touchdown: dict[str, np.ndarray] = {}
        # The first step plans a shift, so there always is one by now.
        assert self._shift is not None
        if self.standing:
            # "stand" only once the base is at rest on the stand's point: on the way there
            # (the shift out of the last step's triangle) the base still moves.
            phase = "stand" if t >= self._shift.t_end else "shift_stand"
        elif u < self._shift_s:
            phase = f"shift_{leg}"
        else:
            phase = f"swing_{leg}"
            if self._swing is None:
                self._swing = self._plan_swing(leg, self._step_start + self._shift_s, t, cmd)
                self._swing_leg = i
            positions[i], velocities[i], accelerations[i] = self._swing.evaluate_floats(t)
            if self._searching:
                depth, vz = search_down(p.touchdown, t - self._swing.t_end)
                positions[i, 2] -= depth
                velocities[i, 2] = vz
            in_contact[i] = False
            touchdown[leg] = self._swing.end_world
        x, v, a = self._shift.evaluate(t)
        return GaitReference.owning(
            t=t,
            gait=self.name,
            phase=phase,
            base_position_world=x[:3],
            base_yaw=x[3],
            base_velocity_world=v[:3],
            base_yaw_rate=v[3],
            base_acceleration_world=a[:3],
            base_yaw_acceleration=a[3],
            in_contact=in_contact,
            foot_position_world=positions,
            foot_velocity_world=velocities,
            foot_acceleration_world=accelerations,
            touchdown_world=touchdown,
        )

    def _settled(self, cmd: Command) -> bool:
        """Zero command, and every leg's next foothold (the hip point of the nominal base: the
        Raibert point at rest) within stand_tolerance_m of its last one."""
        if cmd.vx != 0.0 or cmd.vy != 0.0 or cmd.wz != 0.0:
            return False
        rot = rotation_2d(self._nominal_yaw)
        for leg in FEET:
            last = self._last_planned.get(leg)
            hip = self._nominal_xy + rot @ self._neutral[leg]
            if last is None or float(np.linalg.norm(hip - last)) > self.config.stand_tolerance_m:
                return False
        return True

    def _plan_step(self, t: float, cmd: Command) -> None:
        """Start a step at ``self._step_start``: a stand, or a shift before the next leg's
        swing."""
        self.standing = self._settled(cmd)
        assert self._step is not None
        leg = CRAWL_ORDER[self._step % len(CRAWL_ORDER)]
        self._plan_shift(t, self._step_start, None if self.standing else FEET.index(leg), cmd)

    def _plan_shift(
        self, t: float, t_step_start: float, swing_index: int | None, cmd: Command
    ) -> None:
        """The quintic from the current base state to rest at this step's waypoint (with no
        swing leg, ``None``: the stand's)."""
        p = self.config
        x0, v0, a0 = self._shift.evaluate(t) if self._shift is not None else self._handover
        t_end = t_step_start + p.step_duration_s
        base_xy, yaw = predict_base_xy(
            self._nominal_xy, self._nominal_yaw, cmd.velocity_body, cmd.wz, t_end - t
        )
        offset = rotation_2d(yaw) @ self.com_offset_body_m
        feet = self._stance[:, :2]
        if swing_index is None:
            # Standing: the nominal base, if its CoM is margin_m inside the four feet; else the
            # nearest point that is inside one of their triangles. The nominal stays put.
            com = base_xy + offset
            if support_margin(com, feet[convex_hull_ccw(feet)]) < p.margin_m:
                triangles = [np.delete(feet, i, axis=0) for i in range(len(FEET))]
                candidates = [_into_triangle(com, tri, p.margin_m) for tri in triangles]
                com = min(candidates, key=lambda c: float(np.linalg.norm(c - base_xy - offset)))
        else:
            com = _into_triangle(base_xy + offset, np.delete(feet, swing_index, 0), p.margin_m)
            # Where the feet cannot follow the command (a re-planned foothold held back by the
            # manway), the nominal base is kept within max_lead_m of the feasible one instead of
            # running away from it; the normal sway into each triangle is well inside that lead.
            lead = base_xy - (com - offset)
            excess = float(np.linalg.norm(lead)) - p.max_lead_m
            if excess > 0.0:
                self._nominal_xy = self._nominal_xy - lead * (excess / (excess + p.max_lead_m))
        x1 = np.array([*(com - offset), self._ground_z + cmd.height, yaw])
        distance = float(np.linalg.norm(x1[:2] - x0[:2]))
        room = max(_ray_exit(com, x1[:2] - x0[:2], self._stance[:, :2]) - p.zmp_margin_m, 0.005)
        needed = math.sqrt(5.77 * distance * cmd.height / (_GRAVITY * room))
        self._shift_s = max(p.shift_duration_s - (t - t_step_start), needed, 1e-6)
        self._shift = Quintic(t, self._shift_s, x0, v0, a0, x1, np.zeros(4), np.zeros(4))
        self._shift_s += t - t_step_start

    def _plan_swing(self, leg: str, t_liftoff: float, t: float, cmd: Command) -> SwingTrajectory:
        """Plan the touchdown (Raibert point of the nominal base, then the re-planner)."""
        p = self.config
        t_touchdown = t_liftoff + p.swing_duration_s
        base_td, yaw_td = predict_base_xy(
            self._nominal_xy, self._nominal_yaw, cmd.velocity_body, cmd.wz, t_touchdown - t
        )
        rot = rotation_2d(yaw_td)
        hip_td = base_td + rot @ self._neutral[leg]
        v_world = rot @ cmd.velocity_body
        stance = p.cycle_duration_s - p.swing_duration_s
        planned = raibert_foothold(self._raibert, hip_td, base_td, stance, v_world, v_world, cmd.wz)
        self._last_planned[leg] = planned
        safe = apply_replan(self.replan, leg, planned)
        self.touchdowns.append(TouchdownRecord(leg, t_liftoff, t_touchdown, planned, safe))
        end = np.array([*safe, self._ground_z + self.geometry.foot_radius_m])
        return SwingTrajectory(
            t_liftoff, p.swing_duration_s, self._stance[FEET.index(leg)], end, p.swing_height_m
        )
