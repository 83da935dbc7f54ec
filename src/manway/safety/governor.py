"""The reference governor: the reduced-order layer between a mission and the gaits.

Its state x = (p_ref, v_ref) is the paper's double integrator, driven by nu_safe = CBF filter of
k(x, x_d); the gaits get v_ref plus a saturated pull of the measured base towards p_ref. The
math is in :meth:`ReferenceGovernor.step` and ``docs/safety.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from manway.errors import CommandError, ConfigError
from manway.safety.barrier import Barrier
from manway.safety.desired import SaturatedPD, TangentialTieBreak, saturate
from manway.safety.filter import FilterInfo, SafetyFilter, SafetyFilterConfig
from manway.safety.reduced_sim import step_double_integrator
from manway.validation import boolean, positive

__all__ = ["GovernorConfig", "GovernorStep", "ReferenceGovernor"]


@dataclass(frozen=True)
class GovernorConfig:
    """Parameters of :class:`ReferenceGovernor`, validated on construction (``ConfigError``).

    Attributes:
        filter: run the CBF filter on the barrier (False: nu = nu_d, no safety guarantee).
        poles_per_s: (l_1, l_2) of the HOCBF, 1/s.
        accel_bound_mps2: |nu_i| <= this, m/s^2: the filter's box U and the desired controller's
            saturation nu_max.
        speed_mps: v_max of the desired controller, m/s. Braking stays feasible for
            speed_mps * l_1 <= accel_bound_mps2 (``SafetyFilterConfig.max_approach_speed_mps``).
        kp: K_p of the desired controller, 1/s^2.
        kd: K_d of the desired controller, 1/s.
        tie_break: rotate nu_d around the barrier when it points straight at it (the goal is
            behind the barrier), :class:`~manway.safety.desired.TangentialTieBreak`.
        track_gain: k_track of the pull of the measured base towards p_ref, 1/s.
        track_speed_mps: the pull's saturation, m/s.
        track_filter_s: time constant of the low-pass filter on the measured position the pull
            uses, s (about half a crawl cycle, so that the crawl's sway into each support
            triangle is not fed back into the command).
    """

    filter: bool = True
    poles_per_s: tuple[float, float] = (2.0, 2.0)
    accel_bound_mps2: float = 0.8
    speed_mps: float = 0.25
    kp: float = 1.5
    kd: float = 2.0
    tie_break: bool = True
    track_gain: float = 0.6
    track_speed_mps: float = 0.05
    track_filter_s: float = 1.2

    def __post_init__(self) -> None:
        boolean("governor.filter", self.filter)
        boolean("governor.tie_break", self.tie_break)
        if not isinstance(self.poles_per_s, tuple | list) or len(self.poles_per_s) != 2:
            raise ConfigError(
                f"governor.poles_per_s must be two numbers (l1, l2). Got {self.poles_per_s!r}"
            )
        poles = tuple(
            positive(f"governor.poles_per_s[{i}]", p) for i, p in enumerate(self.poles_per_s)
        )
        object.__setattr__(self, "poles_per_s", poles)
        for name in (
            "accel_bound_mps2",
            "speed_mps",
            "kp",
            "kd",
            "track_gain",
            "track_speed_mps",
            "track_filter_s",
        ):
            object.__setattr__(self, name, positive(f"governor.{name}", getattr(self, name)))


@dataclass(frozen=True, eq=False)
class GovernorStep:
    """What one :meth:`ReferenceGovernor.step` did; vectors (2,), world frame.

    Attributes:
        p_ref_world: p_ref after the step, m.
        v_ref_world: v_ref after the step (within the speed limit), m/s.
        v_command_world: v_ref + the pull, m/s: the gaits' velocity command.
        nu_world: the applied nu (nu_safe, or nu_d with the filter off), m/s^2.
        filter_info: the filter's report; None with the filter off.
        modified: the filter changed nu_d.
        fallback: the filter fell back to braking.
    """

    p_ref_world: np.ndarray
    v_ref_world: np.ndarray
    v_command_world: np.ndarray
    nu_world: np.ndarray
    filter_info: FilterInfo | None
    modified: bool
    fallback: bool


def _vector(key: str, value: object) -> np.ndarray:
    vector = np.asarray(value, dtype=float)
    if vector.shape != (2,) or not (math.isfinite(vector[0]) and math.isfinite(vector[1])):
        raise CommandError(f"{key} must be two finite numbers (x, y). Got {value!r}")
    return vector


class ReferenceGovernor:
    """step = governor.step(goal_world, p_measured_world, speed_limit_mps), once per tick.

    Keeps the double integrator's state x = (p_ref, v_ref) outside the barrier (h >= 0) exactly:
    x is integrated from nu_safe held over the tick with
    :func:`~manway.safety.reduced_sim.step_double_integrator`, and the speed limit only shortens
    v_ref along its direction, which keeps psi_1 = grad h . v_ref + l_1 h >= 0 (``docs/safety.md``).

    Args:
        barrier: h of the filter (e.g. h_path grown by the legs' reach).
        config: the parameters.
        dt_s: the tick, s: the filter's sample time T.
    """

    def __init__(self, barrier: Barrier, config: GovernorConfig, dt_s: float) -> None:
        if not isinstance(config, GovernorConfig):
            raise ConfigError(f"governor.config must be a GovernorConfig. Got {config!r}")
        if not isinstance(barrier, Barrier):
            raise ConfigError(f"governor.barrier must be a Barrier. Got {barrier!r}")
        self.barrier = barrier
        self.config = config
        self.dt_s = positive("governor.dt_s", dt_s)
        self.desired = SaturatedPD(
            kp=config.kp,
            kd=config.kd,
            v_max_mps=config.speed_mps,
            nu_max_mps2=config.accel_bound_mps2,
        )
        self.tie_break = TangentialTieBreak([barrier]) if config.tie_break else None
        # Built also with the filter off, so that a bad pole/tick pair is refused either way.
        safety_filter = SafetyFilter(
            [barrier],
            SafetyFilterConfig(
                accel_bound_mps2=config.accel_bound_mps2,
                poles_per_s=config.poles_per_s,
                sample_time_s=self.dt_s,
            ),
        )
        self.filter = safety_filter if config.filter else None
        self._lp_gain = min(1.0, self.dt_s / config.track_filter_s)
        self._p_ref: np.ndarray | None = None
        self._v_ref = np.zeros(2)
        self._p_lp = np.zeros(2)

    def reset(self, p_world: np.ndarray) -> None:
        """Start at rest at p_world (m): p_ref = p_lp = p_world, v_ref = 0."""
        p = _vector("governor.reset(p_world)", p_world)
        self._p_ref = p.copy()
        self._v_ref = np.zeros(2)
        self._p_lp = p.copy()

    @property
    def p_ref_world(self) -> np.ndarray:
        """p_ref, m (a copy)."""
        return self._reference().copy()

    @property
    def v_ref_world(self) -> np.ndarray:
        """v_ref, m/s (a copy)."""
        self._reference()
        return self._v_ref.copy()

    @property
    def p_filtered_world(self) -> np.ndarray:
        """p_lp, the low-pass filtered measured position, m (a copy)."""
        self._reference()
        return self._p_lp.copy()

    def _reference(self) -> np.ndarray:
        """p_ref, once reset(p_world) has set it."""
        if self._p_ref is None:
            raise CommandError("ReferenceGovernor: call reset(p_world) before stepping it")
        return self._p_ref

    def step(
        self,
        goal_world: np.ndarray,
        p_measured_world: np.ndarray,
        speed_limit_mps: float,
        lateral_limit_mps: float | None = None,
        yaw_rad: float = 0.0,
    ) -> GovernorStep:
        """One tick towards goal_world (m), given the measured base position (m) and the running
        gait's speed limit (m/s):

            p_lp   <- p_lp + min(1, T / tau) (p_meas - p_lp)
            nu     =  filter(x, b(x, k(x, x_d)))        (k saturated PD, b the tie-break)
            x      <- (p + v T + nu T^2 / 2, v + nu T)
            v_ref  <- sat(v_ref, speed_limit)
            v_cmd  =  v_ref + sat(k_track (p_ref - p_lp), track_speed)

        A gait slower sideways than forward (the crawl) gives ``lateral_limit_mps`` and the
        heading ``yaw_rad``: sat then scales v_ref into the ellipse of semi-axes speed_limit
        (along the heading) and lateral_limit, still along v_ref's own direction, so that the
        reference never runs ahead of what the gait follows.
        """
        p_ref = self._reference()
        goal = _vector("governor.step(goal_world)", goal_world)
        p = _vector("governor.step(p_measured_world)", p_measured_world)
        if not (
            isinstance(speed_limit_mps, int | float | np.floating)
            and math.isfinite(speed_limit_mps)
            and speed_limit_mps > 0.0
        ):
            raise CommandError(
                f"governor.step(speed_limit_mps) must be > 0. Got {speed_limit_mps!r}"
            )
        if lateral_limit_mps is not None and not (
            isinstance(lateral_limit_mps, int | float | np.floating)
            and math.isfinite(lateral_limit_mps)
            and lateral_limit_mps > 0.0
            and math.isfinite(yaw_rad)
        ):
            raise CommandError(
                "governor.step(lateral_limit_mps, yaw_rad) must be > 0 and finite. "
                f"Got {lateral_limit_mps!r}, {yaw_rad!r}"
            )
        c = self.config
        # On floats where numpy's per-call cost exceeds the arithmetic (the same operations).
        (lx, ly), (mx, my), gain = self._p_lp.tolist(), p.tolist(), self._lp_gain
        self._p_lp = np.array([lx + (mx - lx) * gain, ly + (my - ly) * gain])
        x = np.array(p_ref.tolist() + self._v_ref.tolist())
        nu = self.desired(x, goal)
        if self.tie_break is not None:
            nu = self.tie_break(x, nu)
        info = None
        if self.filter is not None:
            nu, info = self.filter(x, nu)
        x = step_double_integrator(x, nu, self.dt_s)
        self._p_ref = x[:2]
        self._v_ref = saturate(x[2:], speed_limit_mps, lateral_limit_mps, float(yaw_rad))
        pull = saturate(c.track_gain * (self._p_ref - self._p_lp), c.track_speed_mps)
        return GovernorStep(
            p_ref_world=x[:2].copy(),
            v_ref_world=self._v_ref.copy(),
            v_command_world=self._v_ref + pull,
            nu_world=np.array(nu, dtype=float),
            filter_info=info,
            modified=bool(info is not None and info.modified),
            fallback=bool(info is not None and info.solver == "fallback"),
        )
