"""The diagonal trot Xi_trot(H, vx, vy, wz) with Raibert footholds.

Timing over one period T with duty factor D > 1/2 and double support T_ds = (D - 1/2) T:

=====================  ==========================  =========================
time in the period     pair FR + RL                pair FL + RR
=====================  ==========================  =========================
[0, T_ds)              stance                      stance  (all feet down)
[T_ds, T/2)            swing                       stance
[T/2, T/2 + T_ds)      stance                      stance  (all feet down)
[T/2 + T_ds, T)        stance                      swing
=====================  ==========================  =========================

so each foot is in stance D T and in swing (1 - D) T, and twice a period all four feet are down:
the instants at which the gait selector may hand over to the crawl. A trot started by
:meth:`Trot.start` begins with a double support.

Base: the desired base integrates the command, its body-frame velocity (vx, vy) and yaw rate
wz approaching the command at bounded acceleration (so a gait switch or a command step never
makes the base reference jump in velocity), and its height approaching H at a bounded rate.
Footholds are planned once per swing, at lift-off, by :func:`raibert_foothold` and then passed
through the re-planner hook.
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
    predict_base,
    predict_base_xy,
    raibert_foothold,
    rotation_2d,
)
from manway.locomotion.leg_ik import LegGeometry
from manway.locomotion.reference import (
    Command,
    GaitReference,
    as_contact,
    as_foot_positions,
)
from manway.locomotion.swing import SwingTrajectory
from manway.locomotion.touchdown import (
    GroundSearch,
    TouchdownConfig,
    early_stance,
    early_touchdown,
    late_stance,
    search_down,
)
from manway.robot.conventions import base_rotation
from manway.robot.names import FEET
from manway.types import RobotState
from manway.validation import finite, finite_array, nonnegative, positive

__all__ = ["TROT_PAIRS", "Trot", "TrotConfig"]

#: The diagonal pairs, in the order they swing.
TROT_PAIRS: tuple[tuple[str, str], tuple[str, str]] = (("FR", "RL"), ("FL", "RR"))


@dataclass(frozen=True)
class TrotConfig:
    """Trot configuration (SI units).

    period_s: T, one stride (both pairs swing once), s.
    duty_factor: D, stance fraction of the period, 1/2 < D < 1 (D > 1/2 gives the double
        supports in which the gait may change).
    swing_height_m: apex of the swing above the higher of lift-off and touchdown, m.
    raibert: the foothold rule's gain and offset limit.
    max_speed_mps, max_yaw_rate_radps: the command is limited to these.
    max_acceleration_mps2, max_yaw_acceleration_radps2: how fast the base reference velocity
        approaches the command.
    height_range_m: the commanded height H is clipped to this (min, max), m.
    max_height_rate_mps: the reference height approaches H at most this fast, m/s.
    touchdown: what a late or an early detected touchdown does; a late foot searches at most
        until the other pair lifts off.

    Defaults: T = 0.45 s and D = 0.65 give 0.1575 s swings, 0.29 s stances and 67.5 ms double
    supports; a 0.07 m apex clears tray edges and small obstacles, and the swing's peak vertical
    acceleration (5.77 h / (T_sw / 2)^2, about 65 m/s^2) stays within what the A1's light legs
    track at a 1 kHz whole-body QP. At 0.3 m/s the foot moves +-4 cm about the hip point.
    Why D = 0.65 and not 0.6 (45 ms double supports): a swinging foot ends its curve some 2 cm
    behind its reference and lands late, searching down; walking sideways, the landing pair
    had not yet touched when the other pair lifted off, the robot was for a moment on no pair,
    and the base swayed +-0.25 m/s and bounced 5 cm: at 0.35 m/s sideways with the arm stowed,
    from 0.15 m/s with the arm low, whose CoM is 18 mm further forward (on the estimator and the
    ideal state alike). With D = 0.65 both walk 0.3 m/s sideways within +-0.04 m/s, under a
    2.5 kg payload, a 2 cm CoM offset or a lighter robot too; D = 0.7 sways more again (its
    swings are faster still) (docs/locomotion.md, "Trot").
    """

    period_s: float = 0.45
    duty_factor: float = 0.65
    swing_height_m: float = 0.07
    raibert: RaibertConfig = field(default_factory=RaibertConfig)
    max_speed_mps: float = 0.5
    max_yaw_rate_radps: float = 1.0
    max_acceleration_mps2: float = 1.5
    max_yaw_acceleration_radps2: float = 3.0
    height_range_m: tuple[float, float] = (0.20, 0.30)
    max_height_rate_mps: float = 0.1
    touchdown: TouchdownConfig = field(default_factory=TouchdownConfig)

    def __post_init__(self) -> None:
        positive("TrotConfig.period_s", self.period_s)
        duty = finite("TrotConfig.duty_factor", self.duty_factor)
        if not 0.5 < duty < 1.0:
            raise ConfigError(f"TrotConfig.duty_factor must be in (0.5, 1). Got {duty!r}")
        for name in ("swing_height_m", "max_speed_mps", "max_yaw_rate_radps"):
            nonnegative(f"TrotConfig.{name}", getattr(self, name))
        for name in ("max_acceleration_mps2", "max_yaw_acceleration_radps2", "max_height_rate_mps"):
            positive(f"TrotConfig.{name}", getattr(self, name))
        lo, hi = finite_array("TrotConfig.height_range_m", self.height_range_m, (2,))
        if not 0.0 < lo <= hi:
            raise ConfigError(
                f"TrotConfig.height_range_m must be (min, max) with "
                f"0 < min <= max. Got {self.height_range_m!r}"
            )

    @property
    def stance_duration_s(self) -> float:
        """D T, s."""
        return self.duty_factor * self.period_s

    @property
    def swing_duration_s(self) -> float:
        """(1 - D) T, s."""
        return (1.0 - self.duty_factor) * self.period_s

    @property
    def double_support_s(self) -> float:
        """(D - 1/2) T, s: each of the two all-feet-down intervals per period."""
        return (self.duty_factor - 0.5) * self.period_s


def _clip(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)


class Trot:
    """Diagonal trot. Call :meth:`start` once, then :meth:`step` every tick.

    Args:
        config: timing, swing and limits.
        geometry: leg geometry (hip points, foot radius).
        replan: optional foothold re-planner, applied to each touchdown when it is planned.

    Attributes:
        touchdowns: every planned touchdown, planned and re-planned (x, y), in planning order.
        hold_for_landing: while True, a pair does not lift off while a foot of the other pair
            is still searching for the ground, at most ``touchdown.search_timeout_s`` after its
            curve ended (then that foot is in stance as planned): that pair skips its swing,
            and the trot has all four feet down once the late foot lands. :class:`Locomotion`
            sets it while a change to the crawl is pending, which takes over only from four
            feet on the ground.
    """

    name = "trot"

    def __init__(
        self,
        config: TrotConfig | None = None,
        geometry: LegGeometry | None = None,
        replan: ReplanFn | None = None,
    ) -> None:
        self.config = config if config is not None else TrotConfig()
        self.geometry = geometry if geometry is not None else LegGeometry()
        self.replan = replan
        self.touchdowns: list[TouchdownRecord] = []
        self._neutral = {foot: self.geometry.neutral_xy_trunk(foot) for foot in FEET}
        self.hold_for_landing = False
        self._started = False

    def start(self, previous: GaitReference) -> None:
        """Take over the base state and the (all in contact) feet of ``previous`` at its time."""
        if not previous.all_in_contact:
            raise CommandError(
                f"the trot can only start with all feet in contact; "
                f"{previous.swing_feet} are in swing at t = {previous.t}"
            )
        self._t0 = self._t_prev = previous.t
        self._ground_z = float(np.mean(previous.foot_position_world[:, 2]))
        self._ground_z -= self.geometry.foot_radius_m
        self._px, self._py = previous.base_position_world[:2].tolist()
        self._yaw = previous.base_yaw
        self._height = float(previous.base_position_world[2]) - self._ground_z
        self._vbx, self._vby = (
            rotation_2d(self._yaw).T @ previous.base_velocity_world[:2]
        ).tolist()
        self._wz = previous.base_yaw_rate
        self._stance = previous.foot_position_world.copy()
        self._swing: dict[int, SwingTrajectory] = {}
        self._swing_id: list[int | None] = [None] * len(FEET)
        # The swings (2 cycle + pair) held on the ground for the other pair's late foot.
        self._held: set[int] = set()
        # Feet whose swing curve ended with no contact detected, searching down for the ground.
        self._searching = [False] * len(FEET)
        self._search = GroundSearch(self.config.touchdown, len(FEET))
        self._started = True

    def step(
        self,
        t: float,
        command: Command,
        state: RobotState,
        foot_positions_world: np.ndarray,
        contact: np.ndarray | None = None,
    ) -> GaitReference:
        """The trot reference at time t (s, non-decreasing).

        Args:
            command: the desired Xi(H, vx, vy, wz), limited by the config.
            state: the measured state (its base velocity feeds the Raibert rule).
            foot_positions_world: measured foot centres (4, 3), world, m. At touchdown a
                foot's stance position is latched at its measured (x, y), on the ground (z one
                foot radius above the gait's ground height).
            contact: detected contacts (4,) bool, FEET order, or None (the schedule alone).
                A contact detected late enough in a swing, the foot low enough
                (:func:`~manway.locomotion.touchdown.early_touchdown`), ends it at once; a
                foot not detected when its curve ends stays in swing, searching straight down
                (:func:`~manway.locomotion.touchdown.search_down`) until it is, its stance
                then latched at its measured position, z included; or until the other pair
                lifts off, when it is in stance as planned, at its measured (x, y) and the
                search's depth.
        """
        if not self._started:
            raise CommandError("Trot.step called before Trot.start")
        dt = t - self._t_prev
        if not (math.isfinite(t) and dt >= 0.0):
            raise CommandError(
                f"time must be finite and non-decreasing: t = {t!r} after {self._t_prev!r}"
            )
        feet_measured = as_foot_positions(foot_positions_world)
        detected = as_contact(contact)
        p = self.config
        cmd = command.limited(p.max_speed_mps, p.max_yaw_rate_radps, p.height_range_m)
        self._t_prev = t

        dh = _clip(cmd.height - self._height, p.max_height_rate_mps * dt)
        self._height += dh
        # The base on floats: numpy's call overhead on 2-vectors costs more than the math.
        dvx, dvy = cmd.vx - self._vbx, cmd.vy - self._vby
        norm = math.sqrt(dvx * dvx + dvy * dvy)
        if norm > p.max_acceleration_mps2 * dt:
            scale = p.max_acceleration_mps2 * dt / norm
            dvx, dvy = dvx * scale, dvy * scale
        self._vbx, self._vby = self._vbx + dvx, self._vby + dvy
        dwz = _clip(cmd.wz - self._wz, p.max_yaw_acceleration_radps2 * dt)
        self._wz += dwz
        self._px, self._py, self._yaw = predict_base(
            self._px, self._py, self._yaw, self._vbx, self._vby, self._wz, dt
        )

        c, s = math.cos(self._yaw), math.sin(self._yaw)
        vx, vy = c * self._vbx - s * self._vby, s * self._vbx + c * self._vby
        inv_dt = 1.0 / dt if dt > 0.0 else 0.0
        ax = c * (dvx * inv_dt) - s * (dvy * inv_dt) - self._wz * vy
        ay = s * (dvx * inv_dt) + c * (dvy * inv_dt) + self._wz * vx

        positions = self._stance.copy()
        velocities = np.zeros((4, 3))
        accelerations = np.zeros((4, 3))
        in_contact = np.ones(4, dtype=bool)
        touchdown: dict[str, np.ndarray] = {}
        phase = "double_support"
        period = p.period_s
        cycle = math.floor((t - self._t0) / period)
        u = (t - self._t0) - cycle * period
        measured_xy: np.ndarray | None = None
        liftoffs = [j * 0.5 * period + p.double_support_s for j in range(len(TROT_PAIRS))]
        pairs_swinging = [lo <= u < lo + p.swing_duration_s for lo in liftoffs]
        for j, pair in enumerate(TROT_PAIRS):
            swing_id = 2 * cycle + j
            if pairs_swinging[j] and (
                swing_id in self._held
                or self.hold_for_landing
                and self._swing_id[FEET.index(pair[0])] != swing_id
                and self._searching_pair(TROT_PAIRS[1 - j], t)
            ):
                self._held.add(swing_id)
                pairs_swinging[j] = False
        for j, pair in enumerate(TROT_PAIRS):
            liftoff, swinging = liftoffs[j], pairs_swinging[j]
            if swinging:
                phase = f"swing_{pair[0]}_{pair[1]}"
            for foot in pair:
                i = FEET.index(foot)
                if swinging:
                    swing_id = 2 * cycle + j
                    if self._swing_id[i] != swing_id:
                        self._swing_id[i] = swing_id
                        if measured_xy is None:
                            # The measured world velocity (as measured_base's), at lift-off only
                            # and once for the pair.
                            measured_xy = (base_rotation(state.q) @ state.v[0:3])[:2]
                        self._swing[i] = self._plan_swing(
                            foot,
                            self._t0 + cycle * period + liftoff,
                            t,
                            cmd,
                            np.array([vx, vy]),
                            measured_xy,
                        )
                    swing = self._swing.get(i)
                    if (
                        swing is not None
                        and detected is not None
                        and detected[i]
                        and early_touchdown(
                            p.touchdown,
                            t,
                            swing.t_start,
                            swing.duration_s,
                            feet_measured[i],
                            swing.end_world,
                        )
                    ):
                        self._land(i, early_stance(feet_measured[i], swing.end_world))
                        swing = None
                    if swing is None:  # landed before its curve ended
                        positions[i] = self._stance[i]
                    else:
                        positions[i], velocities[i], accelerations[i] = swing.evaluate_floats(t)
                        in_contact[i] = False
                        touchdown[foot] = swing.end_world
                elif i in self._swing:
                    swing = self._swing[i]
                    depth, vz = search_down(p.touchdown, t - swing.t_end)
                    if detected is None or (detected[i] and not self._searching[i]):
                        del self._swing[i]
                        self._stance[i, :2] = feet_measured[i, :2]
                        self._stance[i, 2] = self._ground_z + self.geometry.foot_radius_m
                        positions[i] = self._stance[i]
                    elif detected[i] or (
                        self._searching[i]
                        and vz < 0.0  # a foot held at the search's depth is not blocked
                        and self._search.blocked(i, t, feet_measured[i, 2])
                    ):
                        self._land(i, late_stance(p.touchdown, feet_measured[i], swing.end_world))
                        positions[i] = self._stance[i]
                    elif pairs_swinging[1 - j] or t - swing.t_end >= p.touchdown.search_timeout_s:
                        # The other pair lifts off (or, held for this foot, the search timed
                        # out): the search ends, the foot is in stance as planned, its
                        # reference where the search has got to.
                        self._land(i, np.array([*feet_measured[i, :2], swing.end_world[2] - depth]))
                        positions[i] = self._stance[i]
                    else:
                        if not self._searching[i]:
                            self._search.begin(i, t, feet_measured[i, 2])
                        self._searching[i] = True
                        positions[i] = swing.end_world
                        positions[i, 2] -= depth
                        velocities[i, 2] = vz
                        in_contact[i] = False
                        touchdown[foot] = swing.end_world

        return GaitReference.owning(
            t=t,
            gait=self.name,
            phase=phase,
            base_position_world=np.array([self._px, self._py, self._ground_z + self._height]),
            base_yaw=self._yaw,
            base_velocity_world=np.array([vx, vy, dh * inv_dt]),
            base_yaw_rate=self._wz,
            base_acceleration_world=np.array([ax, ay, 0.0]),
            base_yaw_acceleration=dwz * inv_dt,
            in_contact=in_contact,
            foot_position_world=positions,
            foot_velocity_world=velocities,
            foot_acceleration_world=accelerations,
            touchdown_world=touchdown,
        )

    def _searching_pair(self, pair: tuple[str, str], t: float) -> bool:
        """A foot of ``pair`` has ended its curve without landing, within the search timeout."""
        timeout = self.config.touchdown.search_timeout_s
        for foot in pair:
            swing = self._swing.get(FEET.index(foot))
            if swing is not None and swing.t_end <= t < swing.t_end + timeout:
                return True
        return False

    def _land(self, i: int, measured_world: np.ndarray) -> None:
        """Foot i found the ground at ``measured_world`` (3,): its stance from now on."""
        del self._swing[i]
        self._searching[i] = False
        self._stance[i] = measured_world

    def _plan_swing(
        self,
        foot: str,
        t_liftoff: float,
        t: float,
        cmd: Command,
        v_ref_xy: np.ndarray,
        v_measured_xy: np.ndarray,
    ) -> SwingTrajectory:
        """Plan the touchdown (Raibert, then the re-planner) and the swing curve to it."""
        p = self.config
        t_touchdown = t_liftoff + p.swing_duration_s
        base_td, yaw_td = predict_base_xy(
            np.array([self._px, self._py]), self._yaw, cmd.velocity_body, cmd.wz, t_touchdown - t
        )
        hip_td = base_td + rotation_2d(yaw_td) @ self._neutral[foot]
        planned = raibert_foothold(
            p.raibert, hip_td, base_td, p.stance_duration_s, v_measured_xy, v_ref_xy, cmd.wz
        )
        safe = apply_replan(self.replan, foot, planned)
        self.touchdowns.append(TouchdownRecord(foot, t_liftoff, t_touchdown, planned, safe))
        end = np.array([*safe, self._ground_z + self.geometry.foot_radius_m])
        i = FEET.index(foot)
        return SwingTrajectory(
            t_liftoff, p.swing_duration_s, self._stance[i], end, p.swing_height_m
        )
