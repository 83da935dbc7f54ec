"""The scene's shapes as triangle meshes, read from the compiled MuJoCo model (the same MJCF the
plant simulates), and the robot's body poses per frame from ``mj_kinematics`` on logged q."""

from __future__ import annotations

import re
from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh

from manway.robot.conventions import q_pin_to_mj
from manway.world import robot_body_ids

__all__ = ["BodyPoses", "GeomMesh", "body_poses", "robot_meshes", "static_meshes"]


@dataclass(frozen=True)
class GeomMesh:
    """One shape: vertices (n, 3), m, in its body's frame (the world's for static geometry),
    faces (m, 3) int, rgba (4,) in [0, 1]; ``body`` the MuJoCo body id (0 for the world);
    ``group`` the name it is drawn under."""

    body: int
    group: str
    vertices: np.ndarray
    faces: np.ndarray
    rgba: np.ndarray


def _primitive(model: mujoco.MjModel, g: int) -> trimesh.Trimesh | None:
    """Geom g as a mesh about its own frame (None for a type not drawn: planes, heightfields)."""
    size = model.geom_size[g]
    kind = model.geom_type[g]
    t = mujoco.mjtGeom
    if kind == t.mjGEOM_BOX:
        return trimesh.creation.box(extents=2.0 * size)
    if kind == t.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    if kind == t.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        mesh.apply_scale(size)
        return mesh
    # MuJoCo's capsule and cylinder lie along their z axis, size = (radius, half-length).
    if kind == t.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(height=2.0 * size[1], radius=size[0], count=[12, 12])
    if kind == t.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2.0 * size[1], sections=16)
    if kind == t.mjGEOM_MESH:
        m = model.geom_dataid[g]
        v0, nv = model.mesh_vertadr[m], model.mesh_vertnum[m]
        f0, nf = model.mesh_faceadr[m], model.mesh_facenum[m]
        return trimesh.Trimesh(
            model.mesh_vert[v0 : v0 + nv].copy(), model.mesh_face[f0 : f0 + nf].copy()
        )
    return None


def _placed(model: mujoco.MjModel, g: int, mesh: trimesh.Trimesh) -> np.ndarray:
    """The mesh's vertices in its body's frame (the geom's pose in its body)."""
    rotation = np.empty(9)
    mujoco.mju_quat2Mat(rotation, model.geom_quat[g])
    return np.asarray(mesh.vertices) @ rotation.reshape(3, 3).T + model.geom_pos[g]


def robot_meshes(model: mujoco.MjModel) -> list[GeomMesh]:
    """The robot's geoms, each in its body's frame, grouped by body name."""
    robot = robot_body_ids(model)
    out = []
    for g in range(model.ngeom):
        body = int(model.geom_bodyid[g])
        mesh = _primitive(model, g) if body in robot else None
        if mesh is None:
            continue
        out.append(
            GeomMesh(
                body,
                model.body(body).name,
                _placed(model, g, mesh),
                np.asarray(mesh.faces),
                model.geom_rgba[g].copy(),
            )
        )
    return out


def static_meshes(model: mujoco.MjModel) -> list[GeomMesh]:
    """The world's geoms (trays, weirs, the wall), merged into one mesh per part and colour:
    the part is the name's prefix (``tray0``, ``tray1``, ``wall``), so a tray can be drawn
    apart (the upper one see-through during a descent)."""
    parts: dict[tuple[str, tuple[float, ...]], list[tuple[np.ndarray, np.ndarray]]] = {}
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != 0:
            continue
        mesh = _primitive(model, g)
        if mesh is None:
            continue
        match = re.match(r"[a-z]+\d*", model.geom(g).name)
        part = match.group(0) if match else "world"
        key = (part, tuple(model.geom_rgba[g].tolist()))
        parts.setdefault(key, []).append((_placed(model, g, mesh), np.asarray(mesh.faces)))
    out = []
    for (part, rgba), pieces in parts.items():
        offsets = np.cumsum([0] + [len(v) for v, _ in pieces[:-1]])
        vertices = np.concatenate([v for v, _ in pieces])
        faces = np.concatenate([f + o for (_, f), o in zip(pieces, offsets, strict=True)])
        out.append(GeomMesh(0, part, vertices, faces, np.array(rgba)))
    return out


@dataclass(frozen=True)
class BodyPoses:
    """position (F, nbody, 3), m, world; wxyz (F, nbody, 4), each body's pose at each frame;
    ``valid`` (F,) False where the frame's q was missing (NaN)."""

    position: np.ndarray
    wxyz: np.ndarray
    valid: np.ndarray


def body_poses(model: mujoco.MjModel, q_frames: np.ndarray) -> BodyPoses:
    """Forward kinematics (``mj_kinematics``) of each row of ``q_frames`` (F, nq), Pinocchio
    order; rows with a NaN are left at the identity and marked invalid."""
    data = mujoco.MjData(model)
    n = q_frames.shape[0]
    position = np.zeros((n, model.nbody, 3))
    wxyz = np.tile([1.0, 0.0, 0.0, 0.0], (n, model.nbody, 1))
    valid = np.all(np.isfinite(q_frames), axis=1)
    for k in np.flatnonzero(valid):
        data.qpos[:] = q_pin_to_mj(q_frames[k])
        mujoco.mj_kinematics(model, data)
        position[k] = data.xpos
        wxyz[k] = data.xquat
    return BodyPoses(position, wxyz, valid)
