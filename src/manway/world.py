"""The column scene, built with MjSpec around the robot's MJCF from a validated dataclass.

Frames and levels: the top tray's upper surface is z = 0 (the robot's ``standing`` keyframe stands
on it as it is) and tray k's upper surface is z = -k * spacing. A tray is a disk of the column's
radius with an optional rectangular manway cut-out and an optional outlet weir. MuJoCo collides
a mesh through its convex hull, so a plate with a hole cannot be one mesh: each tray is tiled by
boxes in the manway's frame, the strips' edges placed on the hole's edges so the hole is exact,
and the disk's rim approximated from inside by strips ``strip_width_m`` wide.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np

from manway.errors import GeometryError
from manway.geometry import TRAY_SPACING_M, Manway, geometry_errors
from manway.robot.description import MJCF_PATH, ContactConfig
from manway.validation import boolean, finite, finite_array, integer, positive

__all__ = [
    "INSPECTION_CAMERA",
    "INSPECTION_CAMERA_YAW_RAD",
    "ColumnConfig",
    "TrayConfig",
    "WeirConfig",
    "build_scene",
    "manway_column",
    "robot_body_ids",
    "scene_spec",
]

#: Geoms of the column collide with the robot and with each other's free objects.
_WORLD_CONTYPE = 1
_WORLD_CONAFFINITY = 1
#: Stiff steel: a 5 ms contact time constant (the robot's, ContactConfig's) keeps a fast
#: falling object from sinking through a plate of a few centimetres.
_WORLD_SOLREF = (ContactConfig.solref_timeconst_s, ContactConfig.solref_dampratio)


@dataclass(frozen=True)
class WeirConfig:
    """An outlet weir: a vertical plate standing on the tray along a chord.

    offset_m: distance of the chord from the column axis, m; direction_yaw_rad: direction
    (world) of the chord's normal from the axis; height_m and thickness_m of the plate. How
    they fit the column is checked by ColumnConfig.
    """

    offset_m: float = 0.9
    direction_yaw_rad: float = 0.0
    height_m: float = 0.05
    thickness_m: float = 0.005

    def __post_init__(self) -> None:
        with geometry_errors():
            for name in ("offset_m", "height_m", "thickness_m"):
                object.__setattr__(self, name, positive(f"weir.{name}", getattr(self, name)))
            yaw = finite("weir.direction_yaw_rad", self.direction_yaw_rad)
            object.__setattr__(self, "direction_yaw_rad", yaw)


@dataclass(frozen=True)
class TrayConfig:
    """One tray: its manway (None for a solid tray) and optional outlet weir."""

    manway: Manway | None = field(default_factory=Manway)
    weir: WeirConfig | None = None

    def __post_init__(self) -> None:
        if self.manway is not None and not isinstance(self.manway, Manway):
            raise GeometryError(f"tray.manway must be a Manway or None. Got {self.manway!r}")
        if self.weir is not None and not isinstance(self.weir, WeirConfig):
            raise GeometryError(f"tray.weir must be a WeirConfig or None. Got {self.weir!r}")


def _default_trays() -> tuple[TrayConfig, ...]:
    return (TrayConfig(manway=Manway()), TrayConfig(manway=None))


@dataclass(frozen=True)
class ColumnConfig:
    """The column: trays stacked ``spacing_m`` apart, top tray first.

    Defaults are the paper's experiment: robot at (0, 0) on the top tray facing +x, manway centre
    at (0.5, 0) with its 0.381 m side along x; the tray below is solid (where a descent lands).
    column_center_m/column_radius_m: the column's axis (x, y, world) and inner radius.
    thickness_m: tray plate thickness (2 cm: thicker than a real tray's sheet, so that a
    contact solver with finite stiffness cannot push a falling object through it).
    wall: add the column's wall (a ring of boxes).
    start_xy_m/start_yaw_rad: the robot's initial base position on the top tray and heading.
    """

    trays: tuple[TrayConfig, ...] = field(default_factory=_default_trays)
    spacing_m: float = TRAY_SPACING_M
    thickness_m: float = 0.02
    column_center_m: tuple[float, float] = (0.5, 0.0)
    column_radius_m: float = 1.2
    wall: bool = True
    wall_height_m: float = 0.6
    strip_width_m: float = 0.1
    start_xy_m: tuple[float, float] = (0.0, 0.0)
    start_yaw_rad: float = 0.0

    def __post_init__(self) -> None:
        with geometry_errors():
            self._check_values()
        self._check_fit()

    def _check_values(self) -> None:
        """Each field on its own: types, signs, finiteness (normalised to floats and tuples)."""
        if not isinstance(self.trays, tuple | list):
            raise GeometryError(f"column.trays must be a sequence of trays. Got {self.trays!r}")
        if len(self.trays) < 2:
            raise GeometryError(f"column.trays needs at least 2 trays. Got {len(self.trays)}")
        for k, tray in enumerate(self.trays):
            if not isinstance(tray, TrayConfig):
                raise GeometryError(f"column.trays[{k}] must be a TrayConfig. Got {tray!r}")
        object.__setattr__(self, "trays", tuple(self.trays))
        for name in (
            "spacing_m",
            "thickness_m",
            "column_radius_m",
            "strip_width_m",
            "wall_height_m",
        ):
            object.__setattr__(self, name, positive(f"column.{name}", getattr(self, name)))
        object.__setattr__(self, "wall", boolean("column.wall", self.wall))
        for name in ("column_center_m", "start_xy_m"):
            x, y = finite_array(f"column.{name}", getattr(self, name), (2,))
            object.__setattr__(self, name, (float(x), float(y)))
        object.__setattr__(
            self, "start_yaw_rad", finite("column.start_yaw_rad", self.start_yaw_rad)
        )

    def _check_fit(self) -> None:
        """The parts together: trays apart, manways and weirs inside the trays, room to start."""
        if self.thickness_m >= self.spacing_m:
            raise GeometryError(
                f"column.thickness_m={self.thickness_m} must be smaller than "
                f"column.spacing_m={self.spacing_m}: the trays would overlap"
            )
        center = np.asarray(self.column_center_m)
        for k, tray in enumerate(self.trays):
            if tray.manway is not None:
                dist = np.linalg.norm(tray.manway.vertices() - center, axis=1)
                if np.any(dist >= self.column_radius_m - self.strip_width_m):
                    raise GeometryError(
                        f"column.trays[{k}].manway (center={tray.manway.center}, "
                        f"size={tray.manway.size_x}x{tray.manway.size_y}, yaw={tray.manway.yaw})"
                        f" is not inside the tray of radius {self.column_radius_m} m"
                    )
            if tray.weir is not None:
                w = tray.weir
                if not (0.0 < w.offset_m < self.column_radius_m):
                    raise GeometryError(
                        f"column.trays[{k}].weir.offset_m must be in (0, "
                        f"{self.column_radius_m}). Got {w.offset_m!r}"
                    )
                if not (0.0 < w.height_m < self.spacing_m - self.thickness_m):
                    raise GeometryError(
                        f"column.trays[{k}].weir.height_m must be in (0, "
                        f"{self.spacing_m - self.thickness_m}). Got {w.height_m!r}"
                    )
        start = np.asarray(self.start_xy_m)
        if np.linalg.norm(start - center) > self.column_radius_m - 0.3:
            raise GeometryError(
                f"column.start_xy_m={self.start_xy_m} leaves no room for the robot "
                f"inside the column of radius {self.column_radius_m} m"
            )
        top = self.trays[0].manway
        if top is not None and top.contains(start, margin=0.0):
            raise GeometryError(f"column.start_xy_m={self.start_xy_m} is inside the top manway")

    def tray_top_z(self, k: int) -> float:
        """Height of tray k's upper surface, m (tray 0 at z = 0)."""
        return -k * self.spacing_m


def _strip_edges(lo: float, hi: float, width: float, fixed: tuple[float, ...]) -> np.ndarray:
    """Edges of strips covering [lo, hi], about ``width`` wide, with every ``fixed`` edge kept."""
    anchors = sorted({lo, hi, *[f for f in fixed if lo < f < hi]})
    edges = [anchors[0]]
    for a, b in zip(anchors[:-1], anchors[1:], strict=True):
        n = max(1, math.ceil((b - a) / width))
        edges.extend(np.linspace(a, b, n + 1)[1:])
    return np.array(edges)


def _tray_boxes(
    cfg: ColumnConfig, tray: TrayConfig
) -> list[tuple[np.ndarray, float, float, float]]:
    """Boxes (centre_xy_world, half_x, half_y, yaw) tiling one tray's disk minus its manway."""
    manway = tray.manway or Manway(center=cfg.column_center_m, size_x=1e-9, size_y=1e-9)
    yaw = manway.yaw
    c_local = manway.to_local(np.asarray(cfg.column_center_m))
    r = cfg.column_radius_m
    hx, hy = 0.5 * manway.size_x, 0.5 * manway.size_y
    boxes = []
    holes = tray.manway is not None
    for y0, y1 in zip(
        *(lambda e: (e[:-1], e[1:]))(
            _strip_edges(
                c_local[1] - r, c_local[1] + r, cfg.strip_width_m, (-hy, hy) if holes else ()
            )
        ),
        strict=True,
    ):
        far = max(abs(y0 - c_local[1]), abs(y1 - c_local[1]))
        if far >= r:
            continue
        half_chord = math.sqrt(r * r - far * far)
        x_lo, x_hi = c_local[0] - half_chord, c_local[0] + half_chord
        pieces = [(x_lo, x_hi)]
        if holes and y0 >= -hy - 1e-12 and y1 <= hy + 1e-12:
            pieces = [(x_lo, min(x_hi, -hx)), (max(x_lo, hx), x_hi)]
        for a, b in pieces:
            if b - a > 1e-6:
                centre_local = np.array([0.5 * (a + b), 0.5 * (y0 + y1)])
                boxes.append((manway.to_world(centre_local), 0.5 * (b - a), 0.5 * (y1 - y0), yaw))
    return boxes


def _quat_z(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def _add_box(
    body: mujoco.MjsBody,
    name: str,
    pos: Sequence[float],
    half: Sequence[float],
    yaw: float,
    rgba: Sequence[float],
) -> None:
    """A static box geom of the column (a tray strip, a weir, a wall panel)."""
    geom = body.add_geom()
    geom.name = name
    geom.type = mujoco.mjtGeom.mjGEOM_BOX
    geom.size = list(half)
    geom.pos = list(pos)
    geom.quat = _quat_z(yaw)
    geom.rgba = list(rgba)
    geom.contype = _WORLD_CONTYPE
    geom.conaffinity = _WORLD_CONAFFINITY
    geom.solref = list(_WORLD_SOLREF)


def scene_spec(cfg: ColumnConfig = ColumnConfig()) -> mujoco.MjSpec:
    """MjSpec of the column with the robot in it (not compiled: callers may add objects)."""
    spec = mujoco.MjSpec.from_file(str(MJCF_PATH))
    spec.modelname = "column"
    world = spec.worldbody
    tray_rgba = (0.62, 0.64, 0.68, 1.0)
    for k, tray in enumerate(cfg.trays):
        z = cfg.tray_top_z(k) - 0.5 * cfg.thickness_m
        for i, (xy, hx, hy, yaw) in enumerate(_tray_boxes(cfg, tray)):
            _add_box(
                world,
                f"tray{k}_plate{i}",
                (xy[0], xy[1], z),
                (hx, hy, 0.5 * cfg.thickness_m),
                yaw,
                tray_rgba,
            )
        if tray.weir is not None:
            w = tray.weir
            half_chord = math.sqrt(cfg.column_radius_m**2 - w.offset_m**2)
            axis = np.array([math.cos(w.direction_yaw_rad), math.sin(w.direction_yaw_rad)])
            xy = np.asarray(cfg.column_center_m) + w.offset_m * axis
            _add_box(
                world,
                f"tray{k}_weir",
                (xy[0], xy[1], cfg.tray_top_z(k) + 0.5 * w.height_m),
                (0.5 * w.thickness_m, half_chord, 0.5 * w.height_m),
                w.direction_yaw_rad,
                (0.5, 0.5, 0.55, 1.0),
            )
    if cfg.wall:
        n = 48
        r = cfg.column_radius_m
        half_len = r * math.tan(math.pi / n) + 0.01
        bottom = cfg.tray_top_z(len(cfg.trays) - 1) - cfg.thickness_m
        top = cfg.wall_height_m
        for i in range(n):
            a = 2 * math.pi * i / n
            xy = np.asarray(cfg.column_center_m) + (r + 0.01) * np.array([math.cos(a), math.sin(a)])
            _add_box(
                world,
                f"wall{i}",
                (xy[0], xy[1], 0.5 * (top + bottom)),
                (0.01, half_len, 0.5 * (top - bottom)),
                a,
                (0.55, 0.5, 0.45, 0.12),
            )
    light = world.add_light()
    light.pos = [cfg.column_center_m[0], cfg.column_center_m[1], 1.5]
    light.dir = [0.0, 0.0, -1.0]
    light.castshadow = False
    camera = world.add_camera()
    camera.name = "overview"
    camera.pos = [-0.5, -0.9, 0.9]
    camera.mode = mujoco.mjtCamLight.mjCAMLIGHT_TARGETBODYCOM
    camera.targetbody = "trunk"
    side = world.add_camera()
    side.name = "side"
    side.pos = [0.25, -0.9, 0.25]
    side.mode = mujoco.mjtCamLight.mjCAMLIGHT_TARGETBODY
    side.targetbody = "trunk"
    _add_inspection_camera(spec)
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    return spec


#: The body camera's name (``inspection``): fixed to the trunk's front-left corner, looking
#: :data:`INSPECTION_CAMERA_YAW_RAD` to the left of the trunk's +x axis, tilted down by
#: :data:`INSPECTION_CAMERA_TILT_RAD`.
INSPECTION_CAMERA = "inspection"
#: Where it sits on the trunk (trunk frame, m): the front-left corner of the body, below its
#: top.
INSPECTION_CAMERA_POS_M = (0.14, 0.09, -0.02)
#: How far left of the heading it looks, rad: the arm's low pose hangs the roller in front of
#: the body's centre line, and this keeps it out of the image (at the edge of the field).
INSPECTION_CAMERA_YAW_RAD = math.radians(40.0)
#: Its tilt below the horizontal, rad: standing at 0.25 m it sees the tray from about 0.4 m
#: out, where a weir or a tray's valves stand.
INSPECTION_CAMERA_TILT_RAD = math.radians(20.0)
#: Its vertical field of view, deg (4:3 images: 69 deg horizontally).
INSPECTION_CAMERA_FOVY_DEG = 55.0


def _add_inspection_camera(spec: mujoco.MjSpec) -> None:
    """The body camera that takes the inspection images, on the trunk. It is part of the
    scene, not of the robot's MJCF, so the robot model (and the plans made on it) stays as it
    is."""
    camera = spec.body("trunk").add_camera()
    camera.name = INSPECTION_CAMERA
    camera.pos = list(INSPECTION_CAMERA_POS_M)
    yaw, tilt = INSPECTION_CAMERA_YAW_RAD, INSPECTION_CAMERA_TILT_RAD
    # MuJoCo's camera looks along its -z axis with +y up: x to its right, y up and tilted
    # towards the view, so -z points along the view's heading, down by the tilt.
    forward = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    up = math.sin(tilt) * forward + np.array([0.0, 0.0, math.cos(tilt)])
    camera.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    camera.alt.xyaxes = [*right, *up]
    camera.fovy = INSPECTION_CAMERA_FOVY_DEG


def build_scene(cfg: ColumnConfig = ColumnConfig()) -> mujoco.MjModel:
    """The compiled column scene with the robot."""
    return scene_spec(cfg).compile()


def manway_column(
    manway: Manway,
    start_xy_m: tuple[float, float] | None = None,
    start_yaw_rad: float = 0.0,
    spacing_m: float = ColumnConfig.spacing_m,
    thickness_m: float = ColumnConfig.thickness_m,
    trays_above: int = 0,
) -> ColumnConfig:
    """The experiments' column: ``manway`` in tray ``trays_above`` (the top one by default)
    under that many solid trays, a solid tray below, the column centred on the manway.
    ``start_xy_m`` defaults to 0.3 m before the manway's -x edge.

    No wall: nothing in an experiment reaches it, and its collision checks cost about a third
    of each physics step (it is drawn in the default scene only)."""
    if start_xy_m is None:
        x, y = manway.to_world(np.array([-0.5 * manway.size_x - 0.3, 0.0]))
        start_xy_m = (float(x), float(y))
    above = (TrayConfig(manway=None),) * integer("trays_above", trays_above, minimum=0)
    return ColumnConfig(
        trays=(*above, TrayConfig(manway=manway), TrayConfig(manway=None)),
        spacing_m=spacing_m,
        thickness_m=thickness_m,
        column_center_m=manway.center,
        start_xy_m=start_xy_m,
        start_yaw_rad=start_yaw_rad,
        wall=False,
    )


def robot_body_ids(model: mujoco.MjModel) -> set[int]:
    """Ids of the robot's bodies in a scene: the ``trunk`` and everything below it."""
    trunk = model.body("trunk").id
    out: set[int] = set()
    for b in range(model.nbody):
        root = b
        while model.body_parentid[root] != 0:
            root = model.body_parentid[root]
        if root == trunk:
            out.add(b)
    return out
