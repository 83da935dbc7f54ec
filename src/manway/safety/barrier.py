"""Barrier functions h(p) of the base position p = (phi_x, phi_y), world frame, m.

The safe set is the 0-superlevel set C = {p : h(p) >= 0}. Every barrier here is quadratic in p,
so its Hessian is a constant matrix; the safety filter relies on that to write the second-order
(HOCBF) condition and its sampled-data correction in closed form (see ``docs/safety.md``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, TypeVar, runtime_checkable

import numpy as np

from manway.errors import ConfigError, GeometryError
from manway.geometry import Manway
from manway.validation import finite, finite_array, positive

__all__ = [
    "GAIT_ELLIPSE_AXES_M",
    "PATH_ELLIPSE_AXES_M",
    "Barrier",
    "CircleBarrier",
    "EllipseBarrier",
    "paper_barriers",
]

T = TypeVar("T")

#: The paper's semi-axes (a along the manway's x axis, b along its y axis), m, of the ellipse of
#: h_path (the filter's barrier) and of h_gait (the trot -> crawl trigger). For the 0.381 m x
#: 0.56 m manway they are beta = (0.997, 1.107) and (2.57, 3.14) times the half sides: h_path's
#: ellipse does not contain the manway's corners (that needs beta >= sqrt(2)); the base may pass
#: over a corner, the feet are kept off the hole by the foothold re-planner.
PATH_ELLIPSE_AXES_M = (0.19, 0.31)
GAIT_ELLIPSE_AXES_M = (0.49, 0.88)


@runtime_checkable
class Barrier(Protocol):
    """What the safety filter needs from a barrier: h, its gradient and its constant Hessian, and
    (for figures and tests) points of its zero level set.

    ``h`` and ``grad`` take a position of shape (2,) or a batch (..., 2), in m, world frame. The
    contract every barrier meets is ``tests/safety/test_barrier_contract.py``.
    """

    @property
    def hessian(self) -> np.ndarray:
        """d^2 h / dp^2, (2, 2), constant, 1/m^2."""
        ...

    def h(self, p: np.ndarray) -> np.ndarray:
        """h(p), dimensionless; shape (...) for p of shape (..., 2)."""
        ...

    def grad(self, p: np.ndarray) -> np.ndarray:
        """dh/dp, 1/m; same shape as p."""
        ...

    def boundary(self, n: int = 200) -> np.ndarray:
        """n points (n, 2) of the level set h = 0, world frame, m."""
        ...


def _checked(check: Callable[..., T], key: str, value: object, *args: object) -> T:
    """``check(key, value, *args)`` of :mod:`manway.validation`, its error raised as the
    GeometryError a barrier that cannot exist is."""
    try:
        return check(key, value, *args)
    except ConfigError as exc:
        raise GeometryError(str(exc)) from None


def _point(key: str, value: object) -> np.ndarray:
    point = _checked(finite_array, key, value, (2,))
    point.setflags(write=False)
    return point


def _ellipse_matrix(a: float, b: float, theta: float) -> np.ndarray:
    """The paper's A(a, b, theta) = R diag(1/a^2, 1/b^2) R^T, written out entry by entry.

    a is the semi-axis along the ellipse's own x axis, rotated by theta (rad) from the world x
    axis; b the semi-axis across it. Units 1/m^2.
    """
    ct, st = math.cos(theta), math.sin(theta)
    ia2, ib2 = 1.0 / a**2, 1.0 / b**2
    off = (ia2 - ib2) * ct * st
    return np.array([[ct**2 * ia2 + st**2 * ib2, off], [off, st**2 * ia2 + ct**2 * ib2]])


@dataclass(frozen=True, eq=False)
class EllipseBarrier:
    """Keeps the base OUTSIDE an ellipse: h(x_phi) = (x_phi - x_bar)^T A (x_phi - x_bar) - 1.

    Expanded as in the paper, h = x_phi^T A x_phi + B x_phi + c with

        A = [[cos^2/a^2 + sin^2/b^2, (1/a^2 - 1/b^2) cos sin],
             [(1/a^2 - 1/b^2) cos sin, sin^2/a^2 + cos^2/b^2]]      (theta in cos, sin)
        B = -2 x_bar^T A  (shape (2,)),   c = x_bar^T A x_bar - 1.

    grad h = 2 A (p - x_bar), Hessian 2 A (positive definite: h is convex, the unsafe set is the
    open ellipse h < 0).

    Attributes:
        center: x_bar, (2,), m, world frame.
        a: semi-axis along the ellipse's x axis, m.
        b: semi-axis along the ellipse's y axis, m.
        theta: orientation of the ellipse's x axis from the world x axis, rad.
        A: (2, 2), 1/m^2.  B: (2,), 1/m.  c: dimensionless.
    """

    center: np.ndarray
    a: float
    b: float
    theta: float = 0.0
    A: np.ndarray = field(init=False, repr=False)
    B: np.ndarray = field(init=False, repr=False)
    c: float = field(init=False, repr=False)
    _hessian: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        center = _point("ellipse.center", self.center)
        a = _checked(positive, "ellipse.a", self.a)
        b = _checked(positive, "ellipse.b", self.b)
        theta = _checked(finite, "ellipse.theta", self.theta)
        A = _ellipse_matrix(a, b, theta)
        B = -2.0 * center @ A
        hessian = 2.0 * A
        for array in (A, B, hessian):
            array.setflags(write=False)
        for name, value in (
            ("center", center),
            ("a", a),
            ("b", b),
            ("theta", theta),
            ("A", A),
            ("B", B),
            ("c", float(center @ A @ center - 1.0)),
            ("_hessian", hessian),
        ):
            object.__setattr__(self, name, value)

    @classmethod
    def from_manway(cls, manway: Manway, beta: float) -> EllipseBarrier:
        """The paper's sizing a = beta d_w / 2, b = beta d_h / 2, centred on the manway.

        d_w = ``manway.size_x`` (along the manway's x axis, theta = ``manway.yaw``) and
        d_h = ``manway.size_y``. The ellipse contains the whole rectangle only for
        beta >= sqrt(2) (the corner (d_w/2, d_h/2) then has (1/beta^2)(1 + 1) <= 1).
        """
        scale = _checked(positive, "ellipse.beta", beta)
        return cls(
            center=manway.center_array,
            a=scale * manway.size_x / 2.0,
            b=scale * manway.size_y / 2.0,
            theta=manway.yaw,
        )

    @property
    def hessian(self) -> np.ndarray:
        """2 A, 1/m^2."""
        return self._hessian

    def boundary(self, n: int = 200) -> np.ndarray:
        """n points (n, 2) of the level set h = 0, counter-clockwise, world frame, m."""
        t = np.linspace(0.0, 2.0 * math.pi, n)
        ct, st = math.cos(self.theta), math.sin(self.theta)
        local_x, local_y = self.a * np.cos(t), self.b * np.sin(t)
        return self.center + np.stack(
            [ct * local_x - st * local_y, st * local_x + ct * local_y], -1
        )

    def h(self, p: np.ndarray) -> np.ndarray:
        """(p - x_bar)^T A (p - x_bar) - 1 for p of shape (2,) or (..., 2)."""
        d = np.asarray(p, dtype=float) - self.center
        return ((d @ self.A) * d).sum(axis=-1) - 1.0

    def grad(self, p: np.ndarray) -> np.ndarray:
        """2 A (p - x_bar), 1/m, same shape as p."""
        return (np.asarray(p, dtype=float) - self.center) @ self._hessian

    def exit_distance(self, p: np.ndarray, direction: np.ndarray) -> float:
        """How far from ``p`` (2,) along ``direction`` (2,, any length but zero) the ray leaves
        the ellipse, m: the larger root s of h(p + s u) = 0 with u the unit direction,
        (u^T A u) s^2 + 2 (d^T A u) s + h(p) = 0 for d = p - x_bar. From inside (h < 0) the
        roots straddle 0, so it is > 0; from outside it is <= 0 when the ray points away.

        Raises:
            GeometryError: a direction of zero length, or non-finite input.
        """
        u = _point("ellipse.direction", direction)
        norm = float(np.hypot(*u))
        if norm == 0.0:
            raise GeometryError("ellipse.direction must not be zero")
        u = u / norm
        d = _point("ellipse.p", p) - self.center
        quad, half = float(u @ self.A @ u), float(d @ self.A @ u)
        h = float(d @ self.A @ d) - 1.0
        # Real roots whenever the ray meets the ellipse; a miss has none (no exit: -inf).
        disc = half * half - quad * h
        if disc < 0.0:
            return -math.inf
        return (-half + math.sqrt(disc)) / quad


@dataclass(frozen=True, eq=False)
class CircleBarrier:
    """Keeps the base INSIDE a circle (the column wall): h(p) = 1 - |p - x_bar|^2 / R^2.

    grad h = -2 (p - x_bar) / R^2, Hessian -2 I / R^2 (h is concave: the safe set is the closed
    disc, the unsafe set its outside).

    Attributes:
        center: x_bar, (2,), m, world frame.
        radius: R, m.
    """

    center: np.ndarray
    radius: float
    _hessian: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        center = _point("circle.center", self.center)
        radius = _checked(positive, "circle.radius", self.radius)
        hessian = -2.0 / radius**2 * np.eye(2)
        hessian.setflags(write=False)
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "radius", radius)
        object.__setattr__(self, "_hessian", hessian)

    @property
    def hessian(self) -> np.ndarray:
        """-2 I / R^2, 1/m^2."""
        return self._hessian

    def boundary(self, n: int = 200) -> np.ndarray:
        """n points (n, 2) of the circle h = 0, counter-clockwise, world frame, m."""
        t = np.linspace(0.0, 2.0 * math.pi, n)
        return self.center + self.radius * np.stack([np.cos(t), np.sin(t)], -1)

    def h(self, p: np.ndarray) -> np.ndarray:
        """1 - |p - x_bar|^2 / R^2 for p of shape (2,) or (..., 2)."""
        d = np.asarray(p, dtype=float) - self.center
        return 1.0 - (d * d).sum(axis=-1) / self.radius**2

    def grad(self, p: np.ndarray) -> np.ndarray:
        """-2 (p - x_bar) / R^2, 1/m, same shape as p."""
        return (np.asarray(p, dtype=float) - self.center) * (-2.0 / self.radius**2)


def paper_barriers(manway: Manway | None = None) -> tuple[EllipseBarrier, EllipseBarrier]:
    """(h_path, h_gait) of the paper's experiment, centred on the manway, a along its x axis."""
    manway = Manway() if manway is None else manway
    h_path = EllipseBarrier(manway.center_array, *PATH_ELLIPSE_AXES_M, manway.yaw)
    h_gait = EllipseBarrier(manway.center_array, *GAIT_ELLIPSE_AXES_M, manway.yaw)
    return h_path, h_gait
