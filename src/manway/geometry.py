"""Planar geometry of the column: the manway rectangle and its frame.

Conventions: positions in metres in the world frame, x forward from the robot's start, z up;
yaw in radians about +z. The manway's ``size_x`` is its side along its own x axis (the paper's
d_w = 0.381 m, the walking direction of the experiment) and ``size_y`` the side along its y axis
(d_h = 0.56 m).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from manway.errors import ConfigError, GeometryError
from manway.validation import finite, finite_array, positive

__all__ = ["Manway", "ellipse_scale", "geometry_errors", "rotation_2d"]

#: The paper's manway: 15 in (0.381 m) along the walking direction, 22 in (0.56 m) across it.
MANWAY_SIZE_X_M = 0.381
MANWAY_SIZE_Y_M = 0.56
#: The paper's spacing between trays, 18 in.
TRAY_SPACING_M = 0.458


@contextmanager
def geometry_errors() -> Iterator[None]:
    """Run :mod:`manway.validation` checks of a geometry: what they refuse is a GeometryError
    (a column, tray or manway that cannot exist), with the same message."""
    try:
        yield
    except GeometryError:
        raise
    except ConfigError as exc:
        raise GeometryError(str(exc)) from None


def rotation_2d(yaw: float) -> np.ndarray:
    """Rotation matrix R(yaw) in SO(2), mapping a vector in a rotated frame to the world frame."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def ellipse_scale(x: float, y: float, semi_x: float, semi_y: float, yaw_rad: float = 0.0) -> float:
    """The factor in (0, 1] that scales (x, y) along its own direction onto or into the ellipse
    of semi-axes semi_x and semi_y whose x axis is turned by yaw_rad (1 when (x, y) is inside
    already). With equal semi-axes it is the radial saturation min(1, r / |(x, y)|)."""
    if yaw_rad != 0.0:
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        x, y = c * x + s * y, c * y - s * x
    norm = math.hypot(x / semi_x, y / semi_y)
    return 1.0 if norm <= 1.0 else 1.0 / norm


@dataclass(frozen=True)
class Manway:
    """The rectangular hole in a tray, seen from above.

    Attributes:
        center: (x, y) of the rectangle's centre in the world frame, m.
        size_x: side along the manway's own x axis, m (paper: d_w).
        size_y: side along the manway's own y axis, m (paper: d_h).
        yaw: rotation of the manway's x axis from the world x axis, rad.
    """

    center: tuple[float, float] = (0.5, 0.0)
    size_x: float = MANWAY_SIZE_X_M
    size_y: float = MANWAY_SIZE_Y_M
    yaw: float = 0.0

    def __post_init__(self) -> None:
        with geometry_errors():
            x, y = finite_array("manway.center", self.center, (2,))
            object.__setattr__(self, "center", (float(x), float(y)))
            for name in ("size_x", "size_y"):
                object.__setattr__(self, name, positive(f"manway.{name}", getattr(self, name)))
            object.__setattr__(self, "yaw", finite("manway.yaw", self.yaw))

    @property
    def center_array(self) -> np.ndarray:
        """Centre as a (2,) array, m, world frame."""
        return np.asarray(self.center, dtype=float)

    @property
    def rotation(self) -> np.ndarray:
        """R(yaw): manway frame -> world frame."""
        return rotation_2d(self.yaw)

    def vertices(self) -> np.ndarray:
        """The four corners v_1..v_4 (4, 2), counter-clockwise, starting at (-x, -y) in the
        manway frame; consecutive vertices share an edge, as the paper's hull(V) needs."""
        hx, hy = 0.5 * self.size_x, 0.5 * self.size_y
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        return self.center_array + local @ self.rotation.T

    def to_local(self, p_world: np.ndarray) -> np.ndarray:
        """World (..., 2) points expressed in the manway frame."""
        return (np.asarray(p_world, dtype=float) - self.center_array) @ self.rotation

    def to_world(self, p_local: np.ndarray) -> np.ndarray:
        """Manway-frame (..., 2) points expressed in the world frame."""
        return self.center_array + np.asarray(p_local, dtype=float) @ self.rotation.T

    def contains(self, p_world: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """True where a world point lies in the rectangle grown by ``margin`` (m) on every side."""
        local = np.abs(self.to_local(p_world))
        return (local[..., 0] <= 0.5 * self.size_x + margin) & (
            local[..., 1] <= 0.5 * self.size_y + margin
        )
