"""A replay drawn in a viser scene: the column, the robot (and the plan's ghost), the overlays,
and :meth:`ReplayScene.show` to put every moving part where it was at one frame."""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np
import viser

from manway.robot.names import CONTACT_POINTS, FEET
from manway.sim.run_log import Replay
from manway.viewer.geometry import body_poses, robot_meshes, static_meshes
from manway.viewer.overlays import OUTLINE_COLOURS, captions, footholds, outlines
from manway.world import build_scene, robot_body_ids

__all__ = ["LAYERS", "ReplayScene"]

#: The layers a viewer can hide, each a scene-tree root.
LAYERS = ("robot", "ghost", "safety", "footholds", "forces")
#: Contact force arrows: metres per newton (a foot of a trot's pair carries ~75 N: 0.3 m).
_ARROW_M_PER_N = 0.004
#: A contact point's arrow is drawn above this force, N.
_MIN_FORCE_N = 1.0
_GHOST_RGB = (70, 220, 120)
_GHOST_OPACITY = 0.35
#: The camera frames at least this much of the scene, m.
_MIN_VIEW_M = 1.0
#: Colour factor of the trays below the top one.
_LOWER_TRAY_SHADE = 0.6
#: A frame whose base is this far below the top tray (m) is under it: the tray is drawn
#: see-through for the whole replay.
_BELOW_TOP_M = -0.05


def _rgb(rgba: np.ndarray) -> tuple[int, int, int]:
    """A [0, 1] RGBA colour as viser's 0-255 RGB."""
    r, g, b = (int(round(255 * c)) for c in rgba[:3])
    return r, g, b


def _segments(polyline: np.ndarray) -> np.ndarray:
    """(n, 3) polyline -> (n - 1, 2, 3) segments."""
    return np.stack([polyline[:-1], polyline[1:]], axis=1)


class ReplayScene:
    """The replay's scene on ``server``: built once, then :meth:`show` per frame."""

    def __init__(self, server: viser.ViserServer, replay: Replay) -> None:
        self.server, self.replay = server, replay
        model = build_scene(replay.column())
        self._bodies = sorted(robot_body_ids(model))
        self._poses = body_poses(model, replay.frames["q"])
        self._ghost_poses = body_poses(model, replay.frames["q_ref"])
        self.captions = captions(replay)
        scene = server.scene
        scene.set_up_direction("+z")
        self.layers = {name: scene.add_frame(f"/{name}", show_axes=False) for name in LAYERS}
        self._add_column(model)
        self._frames = self._add_robot(model, "/robot", _rgb, None)
        self._ghost: list[viser.FrameHandle] = []
        if self._ghost_poses.valid.any():
            # /ghost is the user's switch; /ghost/pose is hidden on frames without a plan.
            self._ghost_pose = scene.add_frame("/ghost/pose", show_axes=False)
            self._ghost = self._add_robot(
                model, "/ghost/pose", lambda _: _GHOST_RGB, _GHOST_OPACITY
            )
        for name, line in outlines(replay).items():
            scene.add_line_segments(
                f"/safety/{name}", _segments(line), OUTLINE_COLOURS[name], thickness=0.006
            )
        self._add_footholds()
        self._targets = [
            scene.add_icosphere(
                f"/footholds/target_{foot}", radius=0.015, color=(220, 0, 220), visible=False
            )
            for foot in FEET
        ]
        self._arrows = [
            scene.add_arrows(
                f"/forces/{point}",
                np.zeros((1, 2, 3)),
                (255, 110, 0),
                shaft_radius=0.007,
                head_radius=0.016,
                head_length=0.035,
                visible=False,
            )
            for point in CONTACT_POINTS
        ]
        self._caption = scene.add_label("/caption", self.captions[0], font_screen_scale=1.2)
        self.frame = -1
        self.show(0)

    def _add_column(self, model: mujoco.MjModel) -> None:
        """The column's trays, weirs and wall; the top tray see-through if the robot goes
        under it."""
        under = bool(np.any(self.replay.frames["q"][:, 2] < _BELOW_TOP_M))
        for i, part in enumerate(static_meshes(model)):
            # The trays share one colour in the MJCF: the lower ones are drawn darker, so the
            # manway shows as a hole onto them.
            lower = part.group.startswith("tray") and part.group != "tray0"
            opacity = float(part.rgba[3]) if part.rgba[3] < 1 else None
            self.server.scene.add_mesh_simple(
                f"/column/{part.group}_{i}",
                part.vertices,
                part.faces,
                color=_rgb((_LOWER_TRAY_SHADE if lower else 1.0) * part.rgba),
                opacity=0.35 if part.group == "tray0" and under else opacity,
                side="double",
            )

    def _add_robot(
        self,
        model: mujoco.MjModel,
        root: str,
        colour: Callable[[np.ndarray], tuple[int, int, int]],
        opacity: float | None,
    ) -> list[viser.FrameHandle]:
        """One frame per robot body under ``root`` (in ``self._bodies`` order), holding its
        geoms; returns the frames."""
        scene = self.server.scene
        names = [model.body(b).name for b in self._bodies]
        frames = [scene.add_frame(f"{root}/{name}", show_axes=False) for name in names]
        for i, geom in enumerate(robot_meshes(model)):
            scene.add_mesh_simple(
                f"{root}/{model.body(geom.body).name}/geom{i}",
                geom.vertices,
                geom.faces,
                color=colour(geom.rgba),
                opacity=opacity,
                cast_shadow=opacity is None,
                receive_shadow=opacity is None,
            )
        return frames

    def _add_footholds(self) -> None:
        scene, marks = self.server.scene, footholds(self.replay)
        for name, points, colour in (
            ("planned", marks.planned, (255, 160, 40)),
            ("replanned_from", marks.replanned_from, (220, 30, 30)),
            ("replanned_to", marks.replanned_to, (30, 200, 60)),
            ("actual", marks.actual, (70, 70, 70)),
        ):
            if len(points):
                scene.add_point_cloud(
                    f"/footholds/{name}",
                    points.astype(np.float32),
                    colour,
                    point_size=0.02,
                    point_shape="circle",
                )
        if len(marks.replanned_from):
            scene.add_line_segments(
                "/footholds/replanned_moves",
                np.stack([marks.replanned_from, marks.replanned_to], axis=1),
                (220, 30, 30),
                thickness=0.004,
            )

    def look_at_robot(self) -> None:
        """Point every new client's camera at the run: from behind-left and above the middle
        of the base's path, far enough to see the path and the ellipses."""
        base = self.replay.frames["q"][:, :3]
        centre = 0.5 * (base.min(axis=0) + base.max(axis=0))
        extent = max(float(np.ptp(base, axis=0).max()), _MIN_VIEW_M)
        for barrier in self.replay.ellipses().values():
            extent = max(extent, 2.0 * max(barrier.a, barrier.b))
        camera = self.server.initial_camera
        camera.look_at = centre
        camera.position = centre + extent * np.array([-0.4, -0.6, 0.55])
        camera.up = (0.0, 0.0, 1.0)

    def set_layer(self, name: str, visible: bool) -> None:
        """Show or hide one of :data:`LAYERS`."""
        self.layers[name].visible = visible

    def show(self, k: int) -> None:
        """Every moving part at frame k: bodies, ghost, contact forces, planned touchdowns,
        caption."""
        a = self.replay.frames
        with self.server.atomic():
            poses = self._poses
            for handle, b in zip(self._frames, self._bodies, strict=True):
                handle.position = poses.position[k, b]
                handle.wxyz = poses.wxyz[k, b]
            if self._ghost:
                ghost = self._ghost_poses
                self._ghost_pose.visible = bool(ghost.valid[k])
                for handle, b in zip(self._ghost, self._bodies, strict=True):
                    handle.position = ghost.position[k, b]
                    handle.wxyz = ghost.wxyz[k, b]
            forces, points = a["contact_force_world_N"][k], a["contact_position_world_m"][k]
            for arrow, force, point in zip(self._arrows, forces, points, strict=True):
                on = bool(np.linalg.norm(force) > _MIN_FORCE_N)
                if on:
                    arrow.points = np.array([[point, point + _ARROW_M_PER_N * force]])
                arrow.visible = on
            for marker, target in zip(self._targets, a["touchdown_target_world_m"][k], strict=True):
                on = bool(np.all(np.isfinite(target)))
                if on:
                    marker.position = target
                marker.visible = on
            self._caption.text = self.captions[k]
            self._caption.position = a["q"][k, :3] + np.array([0.0, 0.0, 0.3])
        self.frame = k
