"""Tracking a transition plan in closed loop: the whole-body QP with the plan's contact sets.

Each 1 ms tick the :class:`PlanTracker` takes the plan's sample at its *plan clock* s:
q^d = q(s), qdot^d = v(s), qddot_ff = a(s), stance set = active(s), and hands them to
:class:`~manway.control.wbc.WholeBodyQP` and the
:class:`~manway.control.impedance.ImpedanceIntegrator` (the same layer 5 the walking controller
uses). Three things make a plan made for a perfect
model work on the simulated robot:

- **Contact-guarded switches.** The plan clock advances one sample per tick, except in front
  of a sample where a contact is planned to touch down: it stops there until that contact is
  detected (the observation's contact detection says it is on a tray for ``debounce_ticks``
  consecutive ticks). While
  it waits, nothing else changes: the contacts planned to lift off at the same instant stay in
  stance, so the robot never lifts a support before the next one carries weight.
- **Caught touch-downs run on.** Where the supports held before a touch-down cannot stop the
  plan's motion within ``max_stop_m`` (the down plan moves the trunk at 0.45 m/s as its rear
  feet land, held by two stretched front legs and the frictionless roller: it ran on 2-5 cm
  off a stopped clock, towards the manway's edges), stopping the clock is not a safe state.
  There the clock runs on; a contact not yet detected stays out of stance and is probed down
  (a *late* contact), and the supports planned to lift off at that instant stay in stance until
  it is detected. Which touch-downs these are is decided once, at construction
  (:attr:`PlanTracker.caught`): the whole-body QP, on the plan's state before the touch-down
  with its supports and a stop as its task, gives the trunk's deceleration a, and the
  stopping distance is |v|^2 / 2a. That figure is the model's; the robot's trunk may not
  stop (an unmodelled load on two front feet and the roller: the trunk slid 2 cm forward
  while the clock waited for the rear feet on the way up, and a hip met the manway's edge).
  So a wait also ends as a caught touch-down once the measured base has moved more than
  ``max_stop_m`` since the wait began (:attr:`PlanTracker.run_on` counts these).
- **Lift-offs held while the base is off the plan.** A support lifts off only with the
  measured base within ``max_liftoff_error_m`` of the plan's: further off, the clock stops in
  front of the lift-off, on the supports it still has, until the QP has brought the base back
  (at most ``max_wait_s``; then it runs on). The arm's links and the legs pass the manway's
  edges with the plan's clearance, about a centimetre once tracked, and they move with the
  base: lifting a support with the base pushed 2-3 cm off it left the robot on fewer supports
  to recover with, and the forearm met the edge (a push of 0.29 m/s 0.19 s before the up
  plan's rear feet lift, the trunk at 0.49 m/s as the roller lands). The clock only stops
  where three or more feet stand before the lift-off (:attr:`PlanTracker.holdable`): on fewer
  (the down plan's two front feet and roller, the rear feet landing) a stop is not a safe
  state: a trial that held there took the base 10 cm off the plan.
- **Probing.** While the clock waits, the waiting contact point's reference moves down
  (world -z) at ``probe_speed_mps``, so a foot or roller that stopped a few mm short of the
  tray (tracking error) reaches it. The move is mapped to the limb's joints by a damped
  least-squares step on the contact point's Jacobian (:func:`limb_correction`). After
  ``max_wait_s`` the tracker gives up: the clock stays stopped (the robot holds that sample's
  pose, a defined safe state) and :attr:`PlanTracker.timed_out` names the contact.
- **An unmodelled load.** The plans and the QP model the trunk as built; a payload, or a
  centre of mass off the model's, holds it off the plan (4 degrees nose-down for 2.9 kg at
  the front), by centimetres at the feet. Over the settle's last ``load_window_s`` the robot
  stands on the plan's first contacts, and the torques the motors apply there (the tracker's
  own command and the measured joints) give the trunk's missing mass and horizontal first
  moment by static balance (:class:`~manway.control.trunk_load.TrunkLoadEstimator`); the QP's
  model carries them from the clock's start (:attr:`PlanTracker.load`).
- **Latched stance points.** A foot in stance is where it actually touched down, not exactly
  where the plan put it. Its leg's joint reference is corrected, every tick, so that under the
  planned base pose the foot is at the latched point: the QP then tracks the planned base with
  a leg reference that agrees with the contact it holds. When the foot lifts off, the
  correction decays with time constant ``release_tau_s`` (no step in the reference). The
  roller rolls and slides on the tray: only its height is latched (which also ends its
  probe, whose depth would otherwise press it into the tray for the whole stance).
- **Swing paths held in the world.** A foot off the stance (swinging, or probed down) passes
  within a centimetre or two of the manway's edges and the tray above. Under the plan's joints
  it would carry the base's tracking error with it (a centimetre of drift under an unmodelled
  load put a rear foot against the top tray's underside on the way up). So its leg's reference
  is corrected, every tick, so that under the *measured* base pose the foot is where the plan
  puts it in the world: with T_d and T_m the planned and measured base poses and p the foot
  under the plan, the leg moves it by T_d T_m^-1 p - p (the same damped least-squares step).
  A base on the plan gives no correction. The roller is not held so: what passes the edges
  there is the arm's long links, not its end, and holding the end turned them towards the
  edges (the extender's least clearance in the main job's ascent fell from 9.2 to 7.0 mm).

Conventions: Pinocchio's (see :mod:`manway.robot.conventions`); contact points are the
``*_foot_site`` and ``roller_site`` frames (the spheres' centres), in
:data:`~manway.robot.names.CONTACT_POINTS` order, the WBC's and the plan's.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, field, fields

import numpy as np
import pinocchio as pin

from manway.control.impedance import ImpedanceConfig, ImpedanceIntegrator
from manway.control.trunk_load import TrunkLoad, TrunkLoadEstimator, loaded_inertia
from manway.control.wbc import WBCConfig, WBCResult, WholeBodyQP
from manway.errors import CommandError, ConfigError, SolveError
from manway.robot import RobotModel
from manway.robot.names import CONTACT_POINTS, FEET, ROLLER
from manway.transition.config import TransitionConfig
from manway.transition.limb_steps import limb_corrections
from manway.transition.plan_file import TransitionPlan
from manway.types import MotorCommand, Observation, RobotState

__all__ = ["PlanTracker", "TrackerTick", "TrackingConfig"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_N = len(CONTACT_POINTS)
_ROLLER = CONTACT_POINTS.index(ROLLER)
_FOOT = np.arange(_N) != _ROLLER
#: The load's window takes every tenth tick: a sample costs about 0.08 ms, and the balance is
#: static, so fifty samples over 0.5 s say what five hundred would.
_LOAD_EVERY_TICKS = 10


@dataclass(frozen=True)
class TrackingConfig:
    """Parameters of :class:`PlanTracker` (validated at construction).

    wbc, impedance: the layer-5 controller. The WBC's friction coefficient is the plan's mu
        (0.6), its leg gains are 4x the walking ones (swing legs carry the plan's motion), and
        it makes up the free limbs' joint friction (``joint_friction``: a swinging rear leg
        lagged 25-47 mrad without, its foot 1 cm off its path at the manway's edge).
    probe_speed_mps: how fast a waiting contact's reference moves down, m/s.
    max_wait_s: longest wait for one touch-down before the tracker gives up, s.
    debounce_ticks: consecutive ticks a contact must be seen touching to count as down.
    release_tau_s: time constant of the latch correction's decay after lift-off, s.
    damping_m: damping of the limb's least-squares step, m (keeps it bounded near a
        singular leg, e.g. a straight knee).
    max_stop_m: the longest stopping distance of the plan's trunk, before a touch-down, at
        which a late contact stops the clock, m; beyond it the clock runs on (a caught
        touch-down, see the module docstring).
    max_liftoff_error_m: the furthest the measured base may be from the plan's when a
        support lifts off, m; further, the clock holds the lift-off (module docstring). The
        plans' own gap to the edges (``env_clearance_m``, 2 cm): a base further off has used
        it up.
    settle_s: before the clock starts, the reference moves from the robot's first measured
        configuration to the plan's first sample over this long (a minimum-jerk blend on the
        configuration manifold), s (>= 0): for a robot that starts near, not at, the plan's
        first pose.
    load_window_s: the settle's last seconds, the robot standing on the plan's first
        contacts, over which the trunk's unmodelled load is identified from the applied
        torques (:class:`~manway.control.trunk_load.TrunkLoadEstimator`) and, once the clock
        starts, added to the QP's model, s (0: none; at most ``settle_s``).
    max_load_kg, max_load_moment_kgm: an identified load heavier than this, or whose first
        moment (the horizontal shift of the trunk's centre times its mass) is larger, is not
        applied: a standing robot that needs it is not standing on the contacts assumed (kg,
        kg m).
    """

    wbc: WBCConfig = field(
        default_factory=lambda: WBCConfig(kp_leg=400.0, kd_leg=40.0, joint_friction=True)
    )
    impedance: ImpedanceConfig = field(default_factory=ImpedanceConfig)
    probe_speed_mps: float = 0.05
    max_wait_s: float = 1.0
    debounce_ticks: int = 3
    release_tau_s: float = 0.15
    damping_m: float = 0.01
    max_stop_m: float = 0.01
    max_liftoff_error_m: float = TransitionConfig.env_clearance_m
    settle_s: float = 0.0
    load_window_s: float = 0.5
    max_load_kg: float = 5.0
    max_load_moment_kgm: float = 0.5

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name in ("wbc", "impedance", "debounce_ticks"):
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"tracking.{f.name} must be a number. Got {value!r}")
            # settle_s and load_window_s may be 0 (none); every other one must be positive.
            bound = ">= 0" if f.name in ("settle_s", "load_window_s") else "> 0"
            if not math.isfinite(value) or value < 0.0 or (value == 0.0 and bound == "> 0"):
                raise ConfigError(f"tracking.{f.name} must be finite and {bound}. Got {value!r}")
        ticks = self.debounce_ticks
        if isinstance(ticks, bool) or not isinstance(ticks, int) or ticks < 1:
            raise ConfigError(f"tracking.debounce_ticks must be an integer >= 1. Got {ticks!r}")


@dataclass(frozen=True)
class TrackerTick:
    """What one tick did: the plan sample used, the stance set, the wait state, the QP result.

    index: plan sample tracked. stance: (5,) bool, CONTACT_POINTS order. waiting: contacts
    the clock waits for (names, empty when running): a touch-down not yet detected, or a
    lift-off held. q_d: the corrected configuration reference (nq,). late: contacts planned
    down at a caught touch-down and not yet detected (names; the clock runs on).
    """

    index: int
    stance: np.ndarray
    waiting: tuple[str, ...]
    q_d: np.ndarray
    wbc: WBCResult
    late: tuple[str, ...] = ()


def _limb_joints(robot: RobotModel, frame_id: int) -> list[int]:
    """Ids of the 1-DoF joints between the trunk and a frame (its limb)."""
    model = robot.model
    support = model.supports[model.frames[frame_id].parentJoint]
    return [j for j in support if j > 0 and model.joints[j].nv == 1]


class PlanTracker:
    """Layer 5 driven by a :class:`~.plan_file.TransitionPlan` (see the module docstring).

    Args:
        robot: the controller's model (the plan's model: same MJCF).
        plan: the 1 ms plan, world frame of the scene it is run in.
        config: parameters.

    Attributes:
        index: the plan clock, as a sample index.
        done: the clock has reached the plan's last sample (it then holds it).
        timed_out: the contact whose touch-down was waited for longer than ``max_wait_s``
            (empty otherwise). The tracker then holds the pose it waited in.
        waited_s: total time the clock stood still for a touch-down, s.
        late_s: total time a caught touch-down's contact was late (the clock running), s.
        run_on: waits that ended as caught touch-downs because the measured base moved more
            than ``max_stop_m`` while the clock stood still.
        held_s: total time the clock held a lift-off with the base off the plan, s;
            held_run_on: holds that reached ``max_wait_s`` and lifted off.
        holdable: (n_samples,) bool, the samples in front of which the clock may hold a
            lift-off (one lifts off there, and three or more feet stand on the sample before).
        caught: (n_samples,) bool, the samples whose touch-down the clock does not wait for.
        stop_distance_m: the trunk's stopping distance before each touch-down, m, by sample
            (NaN where no contact touches down).
        load: the trunk load the QP's model carries now: the constructor's ``load`` (one
            identified earlier, e.g. in a mission's earlier transition) until the settle
            identifies one, then that one (None: the model as built).
        identified: the load this run identified during its settle (None before the clock
            starts or without a load window); identified_applied: whether it went into the
            QP's model (not when it is beyond ``max_load_kg`` or ``max_load_moment_kgm``).
    """

    def __init__(
        self,
        robot: RobotModel,
        plan: TransitionPlan,
        config: TrackingConfig = TrackingConfig(),
        load: TrunkLoad | None = None,
    ) -> None:
        if plan.q.shape[1] != robot.nq or plan.v.shape[1] != robot.nv:
            raise ConfigError(
                f"plan is for nq={plan.q.shape[1]}, nv={plan.v.shape[1]}; the robot has "
                f"nq={robot.nq}, nv={robot.nv}"
            )
        self.robot, self.plan, self.config = robot, plan, config
        self.wbc = WholeBodyQP(robot, config.wbc)
        # The QP's own copy of the model, for the load it may carry: copying it takes 0.8 ms,
        # here rather than on the tick the clock starts.
        self.wbc.set_base_inertia(robot.model.inertias[robot.trunk_joint])
        self.integrator = ImpedanceIntegrator(robot, config.impedance)
        self._frames = tuple(robot.foot_frames) + (robot.roller_frames[0],)
        joints = [_limb_joints(robot, f) for f in self._frames]
        self._limbs = [np.array([robot.model.joints[j].idx_v for j in js]) for js in joints]
        self._limb_q = [np.array([robot.model.joints[j].idx_q for j in js]) for js in joints]
        # The compiled corrections' inputs: each point's limb columns padded with -1, and room
        # for two rows a point (a latched or probed correction, and a world-frame hold).
        longest = max(len(limb) for limb in self._limbs)
        self._columns = np.full((_N, longest), -1, dtype=np.int64)
        for c, limb in enumerate(self._limbs):
            self._columns[c, : len(limb)] = limb
        self._row_jacobians = np.zeros((2 * _N, 3, robot.nv))
        self._row_targets = np.zeros((2 * _N, 3))
        # Compiled (or loaded from numba's cache) here, not on the first tick that needs it.
        limb_corrections(self._row_jacobians, self._columns[[0] * 2 * _N], self._row_targets, 1.0)
        self._decay = math.exp(-plan.dt / config.release_tau_s)
        self._max_wait_ticks = int(math.ceil(config.max_wait_s / plan.dt))
        self._settle_ticks = int(round(config.settle_s / plan.dt))
        self._load_ticks = int(round(min(config.load_window_s, config.settle_s) / plan.dt))
        self._load_estimator = TrunkLoadEstimator(robot)
        self._known_load = load
        self.load: TrunkLoad | None = None
        self.stop_distance_m = self._stop_distances()
        self.caught = self.stop_distance_m > config.max_stop_m
        before = plan.active[:-1]
        self.holdable = np.zeros(plan.t.size, dtype=bool)
        self.holdable[1:] = (before & ~plan.active[1:]).any(axis=1) & (
            before[:, : len(FEET)].sum(axis=1) >= 3
        )
        self.reset()

    def reset(self) -> None:
        """Back to the plan's first sample, nothing latched."""
        self.index = 0
        self.done = False
        self.timed_out = ""
        self.waited_s = 0.0
        self.late_s = 0.0
        self.run_on = 0
        self.held_s = 0.0
        self.held_run_on = 0
        self._hold_ticks = 0
        self._wait_from = np.full(3, np.nan)
        self._stance = self.plan.active[0].copy()
        self._late = np.zeros(_N, dtype=bool)
        self._kept = np.zeros(_N, dtype=bool)
        self._late_ticks = 0
        self._seen = np.zeros(_N, dtype=int)
        self._latch = np.full((_N, 3), np.nan)
        self._correction = [np.zeros(len(limb)) for limb in self._limbs]
        self._probe = np.zeros(_N)
        self._wait_ticks = 0
        self._settled_ticks = 0
        self._settle_from: np.ndarray | None = None
        self._load_estimator.reset()
        self._set_load(self._known_load)
        self.identified: TrunkLoad | None = None
        self.identified_applied = False
        self._last_motor: MotorCommand | None = None
        self.wbc.reset()
        self.integrator.reset()

    @property
    def planned_contact(self) -> np.ndarray:
        """The contacts the plan expects now, (5,) bool, CONTACT_POINTS order: those held and
        those its next sample sets down (the clock waits for them, so they are due), and the
        late ones."""
        nxt = min(self.index + 1, self.plan.t.size - 1)
        return self._stance | self._late | self.plan.active[nxt]

    # ------------------------------------------------------------------------------ tick
    def step(self, observation: Observation) -> tuple[MotorCommand, TrackerTick]:
        """One tick on the observed state; ``observation.contact`` (5,) bool, CONTACT_POINTS
        order, says which contact points are detected on a tray now."""
        state = observation.state
        touching = np.asarray(observation.contact)
        if touching.shape != (_N,) or touching.dtype != bool:
            raise CommandError(
                f"observation.contact must be ({_N},) booleans. Got {touching.dtype} "
                f"{touching.shape}"
            )
        self._seen = np.where(touching, self._seen + 1, 0)
        down = self._seen >= self.config.debounce_ticks
        plan = self.plan
        # Contacts whose current stance the robot has confirmed: latch where they are.
        # A non-finite measurement latches NaN, which the corrections skip (and the QP falls
        # back on): the next finite one latches again.
        latching = np.flatnonzero(self._stance & down)
        if latching.size:
            self._latch[latching] = self._frame_positions(state.q)[latching]
        if self._settle_from is None:
            self._settle_from = state.q.copy()
        settle_tick = self._settled_ticks
        settling = settle_tick < self._settle_ticks
        if settling and settle_tick >= self._settle_ticks - self._load_ticks:
            if (self._settle_ticks - settle_tick) % _LOAD_EVERY_TICKS == 0:
                self._sample_load(state)
        elif not settling and self.identified is None and self._load_estimator.samples:
            self._identify_load()
        self._land_late(down)
        waiting = self._advance(down, state.q)
        i = self.index
        moving = waiting.size == 0 and not self.done and not settling
        if settling:
            q_d, v_d = self._settle_reference(settle_tick)
        else:
            q_d = plan.q[i].copy()
            v_d = plan.v[i].copy() if moving else np.zeros(self.robot.nv)
        qdd_ff = plan.a[i] if moving else None
        self._apply_corrections(q_d, state.q)
        result = self.wbc.solve(state, q_d, v_d, self._stance, qdd_ff=qdd_ff)
        motor = self.integrator.step(state, result.qdd, result.tau)
        self._last_motor = motor
        names = tuple(CONTACT_POINTS[c] for c in waiting)
        late = tuple(CONTACT_POINTS[c] for c in np.flatnonzero(self._late))
        return motor, TrackerTick(i, self._stance.copy(), names, q_d, result, late)

    def _sample_load(self, state: RobotState) -> None:
        """One standstill tick for the load: the torques the last command applies at the
        measured joints (the drivers' law, tau* + K_p (q^n - q) + K_d (qd^n - qd))."""
        motor = self._last_motor
        if motor is None or int(self._stance[:4].sum()) < 3:
            return
        q = state.q[self.robot.actuated_q_index]
        dq = state.v[self.robot.actuated_v_index]
        tau = motor.tau + motor.kp * (motor.q - q) + motor.kd * (motor.dq - dq)
        if np.isfinite(tau).all() and np.isfinite(state.q).all():
            # A stance leg stretched straight tells nothing of the load: that tick is left out.
            with contextlib.suppress(SolveError):
                normal = np.asarray(self.config.wbc.roller_normal_world, dtype=float)
                self._load_estimator.add(state.q, tau, self._stance, normal)

    def _identify_load(self) -> None:
        """The settle's load, into the QP's model unless it is beyond the bounds."""
        load = self._load_estimator.estimate()
        self.identified = load
        c = self.config
        moment = math.hypot(*load.first_moment_kgm[:2].tolist())
        if abs(load.mass_kg) <= c.max_load_kg and moment <= c.max_load_moment_kgm:
            self._set_load(load)
            self.identified_applied = True

    def _set_load(self, load: TrunkLoad | None) -> None:
        """The QP's trunk: the robot's with ``load`` added (None: the robot's)."""
        if load is None and self.load is None:
            return
        trunk = self.robot.model.inertias[self.robot.trunk_joint]
        self.wbc.set_base_inertia(trunk if load is None else loaded_inertia(trunk, load))
        self.load = load

    def _advance(self, down: np.ndarray, q_measured: np.ndarray) -> np.ndarray:
        """Move the plan clock one sample unless a planned touch-down is not yet detected
        (and the measured base ``q_measured`` holds still while it waits).

        Returns the contacts waited for (indices)."""
        plan = self.plan
        if self._settled_ticks < self._settle_ticks:
            self._settled_ticks += 1
            return np.zeros(0, dtype=int)
        if self.index >= plan.t.size - 1:
            self.done = True
            return np.zeros(0, dtype=int)
        nxt = self.index + 1
        # Only a plan's lift-off sample is holdable, so the rest of the tick pays one lookup.
        leaving = np.zeros(0, dtype=int)
        if self.holdable[nxt] and not self.timed_out:
            leaving = np.flatnonzero(self._stance & ~plan.active[nxt] & ~self._kept)
        if leaving.size:
            off = float(np.linalg.norm(q_measured[:3] - plan.q[self.index, :3]))
            # A non-finite measurement is not off the plan: the wait for touch-downs decides.
            if off > self.config.max_liftoff_error_m:
                if self._hold_ticks < self._max_wait_ticks:
                    self._hold_ticks += 1
                    self.held_s += plan.dt
                    return leaving
                if self._hold_ticks == self._max_wait_ticks:
                    self._hold_ticks += 1
                    self.held_run_on += 1
        arriving = np.flatnonzero(plan.active[nxt] & ~plan.active[self.index])
        missing = arriving[~down[arriving]]
        if missing.size and not self.timed_out and not self.caught[nxt]:
            if self._wait_ticks == 0 or not np.isfinite(self._wait_from).all():
                self._wait_from = q_measured[:3].copy()
            # A non-finite measurement is no drift: the wait goes on.
            drift = float(np.linalg.norm(q_measured[:3] - self._wait_from))
            if drift > self.config.max_stop_m:
                self.run_on += 1
                return self._move_clock(nxt, missing)
            self._wait_ticks += 1
            self.waited_s += plan.dt
            self._probe[missing] += self.config.probe_speed_mps * plan.dt
            if self._wait_ticks > self._max_wait_ticks:
                self.timed_out = CONTACT_POINTS[int(missing[0])]
            return missing
        if self.timed_out:
            return missing
        return self._move_clock(nxt, missing)

    def _move_clock(self, nxt: int, missing: np.ndarray) -> np.ndarray:
        """The clock to sample ``nxt``; the contacts it sets down and are not yet detected
        (``missing``) are late, and the supports they replace stay until they land."""
        plan = self.plan
        self._wait_ticks = 0
        self._hold_ticks = 0
        self.index = nxt
        leaving = self._stance & ~plan.active[nxt] & ~self._kept
        if missing.size:
            self._late[missing] = True
            self._kept |= leaving
            leaving[:] = False
        self._release(leaving)
        self._stance = (plan.active[nxt] & ~self._late) | self._kept
        return np.zeros(0, dtype=int)

    def _land_late(self, down: np.ndarray) -> None:
        """Late contacts join the stance once detected (the probe moves the others down); with
        none late any more, the supports kept for them are released."""
        if not self._late.any():
            return
        landed = self._late & down
        self._late &= ~down
        self._stance |= landed & self.plan.active[self.index]
        if self._late.any():
            self._late_ticks += 1
            self.late_s += self.plan.dt
            self._probe[self._late] += self.config.probe_speed_mps * self.plan.dt
            if self._late_ticks > self._max_wait_ticks and not self.timed_out:
                self.timed_out = CONTACT_POINTS[int(np.flatnonzero(self._late)[0])]
            return
        self._late_ticks = 0
        released = self._kept & ~self.plan.active[self.index]
        self._release(released)
        self._stance &= ~released
        self._kept[:] = False

    def _release(self, contacts: np.ndarray) -> None:
        """Forget the latch and the probe of contacts that leave the stance."""
        self._latch[contacts] = np.nan
        self._probe[contacts] = 0.0

    def _stop_distances(self) -> np.ndarray:
        """The trunk's stopping distance before each touch-down (see the module docstring), m,
        by sample; NaN where none touches down."""
        plan, robot = self.plan, self.robot
        distances = np.full(plan.t.size, np.nan)
        touchdowns = np.flatnonzero((plan.active[1:] & ~plan.active[:-1]).any(axis=1)) + 1
        for n in touchdowns.tolist():
            before = n - 1
            velocity = plan.v[before, :3]
            speed = float(np.linalg.norm(velocity))
            if speed == 0.0:
                distances[n] = 0.0
                continue
            state = RobotState(q=plan.q[before].copy(), v=plan.v[before].copy(), t=0.0)
            stop = self.wbc.solve(state, plan.q[before], np.zeros(robot.nv), plan.active[before])
            self.wbc.reset()
            deceleration = -float(stop.qdd[:3] @ velocity) / speed
            ok = stop.ok and deceleration > 0.0
            distances[n] = speed**2 / (2.0 * deceleration) if ok else math.inf
        return distances

    def _apply_corrections(self, q_d: np.ndarray, q_measured: np.ndarray) -> None:
        """Latch, probe and release corrections of each limb's joints, and the world-frame
        hold of the points off the stance under the measured base ``q_measured``, into q_d (in
        place).

        The limbs are disjoint, so every limb's Jacobian at the uncorrected q_d (computed once)
        is the one its own correction needs."""
        latched = self._stance & ~np.isnan(self._latch[:, 0])
        # A latched point already includes whatever probing brought it down.
        self._probe[latched] = 0.0
        corrected = latched | (self._probe > 0.0)
        # Feet only (the module docstring); a non-finite measured base (the QP falls back on
        # that tick) holds nothing.
        held = ~self._stance & _FOOT if np.isfinite(q_measured[:7]).all() else np.zeros(_N, bool)
        indices = np.flatnonzero(corrected | held)
        if indices.size:
            model, data = self.robot.model, self.robot.data
            pin.computeJointJacobians(model, data, q_d)
            pin.updateFramePlacements(model, data)
            # T_d T_m^-1: the measured base carried onto the planned one.
            onto_plan = pin.XYZQUATToSE3(q_d[:7]) * pin.XYZQUATToSE3(q_measured[:7]).inverse()
            jacobians, targets = self._row_jacobians, self._row_targets
            rows: list[int] = []
            for c in indices.tolist():
                frame = self._frames[c]
                point = data.oMf[frame].translation
                jacobian = pin.getFrameJacobian(model, data, frame, _LWA)[:3]
                if corrected[c]:
                    target = targets[len(rows)]
                    target[:] = (0.0, 0.0, -self._probe[c])
                    if latched[c]:
                        target += self._latch[c] - point
                        if c == _ROLLER:
                            # It rolls and slides: only its height is held.
                            target[:2] = 0.0
                    jacobians[len(rows)] = jacobian
                    rows.append(c)
                if held[c]:
                    targets[len(rows)] = onto_plan.act(point) - point
                    jacobians[len(rows)] = jacobian
                    rows.append(c)
            k = len(rows)
            steps = iter(
                limb_corrections(
                    jacobians[:k], self._columns[rows], targets[:k], self.config.damping_m
                ).tolist()
            )
            for c in indices.tolist():
                n = len(self._limbs[c])
                if corrected[c]:
                    self._correction[c] = np.array(next(steps)[:n])
                if held[c]:
                    q_d[self._limb_q[c]] += next(steps)[:n]
        for c in range(_N):
            if not corrected[c]:
                self._correction[c] *= self._decay
            q_d[self._limb_q[c]] += self._correction[c]

    def _settle_reference(self, tick: int) -> tuple[np.ndarray, np.ndarray]:
        """q and v, on settle tick ``tick``, of the minimum-jerk blend from the first
        measurement to the plan's start."""
        duration = self._settle_ticks * self.plan.dt
        u = tick * self.plan.dt / duration
        s = u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
        s_dot = 30.0 * u**2 * (1.0 - u) ** 2 / duration
        model, start, end = self.robot.model, self._settle_from, self.plan.q[0]
        return pin.interpolate(model, start, end, s), s_dot * pin.difference(model, start, end)

    def _frame_positions(self, q: np.ndarray) -> np.ndarray:
        """(5, 3) world positions of the contact frames at q."""
        self.robot.forward(q)
        return np.array([self.robot.data.oMf[f].translation for f in self._frames])
