"""What only the simulator knows: its contacts and geometry, for scorers (metrics, fall and
collision checks) and for :class:`~manway.sim.sensing.IdealSensing`. No policy reads this."""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from manway.errors import ConfigError
from manway.geometry import Manway
from manway.robot.names import CONTACT_POINTS, FEET, ROLLER
from manway.sim.plant import MuJoCoPlant
from manway.world import ColumnConfig, robot_body_ids

__all__ = [
    "SceneTruth",
    "bodies_touching_world",
    "contact_point_forces",
    "feet_touching",
    "unplanned_contacts",
]

#: The contact points' bodies, CONTACT_POINTS order.
_CONTACT_BODIES = tuple(c if c == ROLLER else f"{c}_foot" for c in CONTACT_POINTS)


def feet_touching(plant: MuJoCoPlant) -> np.ndarray:
    """(4,) bool, FEET order: which foot touches the world now."""
    return bodies_touching_world(plant, [f"{leg}_foot" for leg in FEET])


def bodies_touching_world(plant: MuJoCoPlant, bodies: Sequence[str]) -> np.ndarray:
    """(len(bodies),) bool: which of these bodies touches the world now."""
    touching = np.zeros(len(bodies), dtype=bool)
    names = {name: i for i, name in enumerate(bodies)}
    for c in plant.contacts():
        if c.body1 == "world" and c.body2 in names:
            touching[names[c.body2]] = True
        elif c.body2 == "world" and c.body1 in names:
            touching[names[c.body1]] = True
    return touching


def contact_point_forces(plant: MuJoCoPlant) -> np.ndarray:
    """(5,) the normal force the world exerts on each contact point now, N, CONTACT_POINTS
    order (0: not touching)."""
    force = np.zeros(len(_CONTACT_BODIES))
    index = {name: i for i, name in enumerate(_CONTACT_BODIES)}
    for c in plant.contacts():
        body = c.body2 if c.body1 == "world" else c.body1 if c.body2 == "world" else ""
        i = index.get(body)
        if i is not None:
            force[i] += abs(float(c.force_world @ c.normal_world))
    return force


def unplanned_contacts(plant: MuJoCoPlant) -> list[tuple[str, str]]:
    """Contacts with the world (or between robot bodies) other than feet and roller on the world."""
    allowed = {f"{leg}_foot" for leg in FEET} | {ROLLER}
    out = []
    for c in plant.contacts():
        pair = {c.body1, c.body2}
        if "world" in pair and (pair - {"world"}) <= allowed:
            continue
        out.append((c.body1, c.body2))
    return out


class SceneTruth:
    """The scene's geometry as the simulator has it: contact points by tray, the plates that
    border the manway of tray ``tray`` (the one the robot walks up to or climbs through), the
    robot's collision geoms.

    A foot stands on those plates, so its distance to them is no clearance; but a foot whose
    centre is below a plate's top is passing its edge (or under it), where the plate may only
    be missed: :meth:`feet_below_edges_clearance` and :meth:`feet_against_edges` score that."""

    def __init__(self, plant: MuJoCoPlant, column: ColumnConfig, tray: int = 0) -> None:
        m = plant.model
        self.plant = plant
        # The contact points' bodies and geoms share their names; CONTACT_POINTS order.
        self.contact_bodies = [c if c == ROLLER else f"{c}_foot" for c in CONTACT_POINTS]
        self.contact_geoms = [m.geom(name).id for name in self.contact_bodies]
        self._contact_index = {g: i for i, g in enumerate(self.contact_geoms)}
        if not 0 <= tray < len(column.trays):
            raise ConfigError(f"tray must be in 0..{len(column.trays) - 1}. Got {tray!r}")
        self.tray = tray
        manway = column.trays[tray].manway
        self.edge_geoms = []
        self.tray_of_geom = {}
        for g in range(m.ngeom):
            name = m.geom(g).name
            if not name.startswith("tray"):
                continue
            self.tray_of_geom[g] = int(name[4 : name.index("_")])
            own_plate = name.startswith(f"tray{tray}_plate")
            if manway is not None and own_plate and _borders(m, g, manway):
                self.edge_geoms.append(g)
        # Each edge plate's top (world z): a world box's highest point, from its rotation.
        self._edge_top_z = []
        for g in self.edge_geoms:
            rotation = np.zeros(9)
            mujoco.mju_quat2Mat(rotation, m.geom_quat[g])
            extent = np.abs(rotation.reshape(3, 3)[2]) @ m.geom_size[g]
            self._edge_top_z.append(float(m.geom_pos[g][2] + extent))
        self._feet = [self.contact_geoms[i] for i in range(len(FEET))]
        self._foot_set = set(self._feet)
        self._edge_top = dict(zip(self.edge_geoms, self._edge_top_z, strict=True))
        robot = robot_body_ids(m)
        robot_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] in robot]
        self.body_geoms = [
            g
            for g in robot_geoms
            if (m.geom_contype[g] or m.geom_conaffinity[g]) and g not in self._contact_index
        ]
        self._fromto = np.zeros(6)

    def see_through_upper_tray(self) -> None:
        """Draw the manway's tray and those above it translucent: the robot spends half a
        transition under it."""
        for g, k in self.tray_of_geom.items():
            if k <= self.tray:
                self.plant.model.geom_rgba[g, 3] = 0.35

    def feet_on_tray(self, tray: int) -> list[str]:
        """Feet touching tray ``tray`` now."""
        d = self.plant.data
        feet = set()
        for c in d.contact[: d.ncon]:
            for g, other in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                leg = self._contact_index.get(int(g))
                if leg is not None and leg < 4 and self.tray_of_geom.get(int(other)) == tray:
                    feet.add(FEET[leg])
        return sorted(feet)

    def clearance(self, cap_m: float = 0.3) -> float:
        """Smallest distance (m, capped at ``cap_m``) from a robot geom other than the contact
        points to the hole's edge plates; negative when penetrating."""
        m, d = self.plant.model, self.plant.data
        best = cap_m
        for g in self.body_geoms:
            for e in self.edge_geoms:
                best = min(best, mujoco.mj_geomDistance(m, d, g, e, cap_m, self._fromto))
        return float(best)

    def feet_below_edges_clearance(self, cap_m: float = 0.3) -> float:
        """Smallest distance (m, capped at ``cap_m``) from a foot to an edge plate whose top
        is above the foot's centre (the foot passing the edge, not standing on the plate);
        negative when penetrating."""
        m, d = self.plant.model, self.plant.data
        best = cap_m
        for g in self._feet:
            z = d.geom_xpos[g][2]
            for e, top in zip(self.edge_geoms, self._edge_top_z, strict=True):
                if z < top:
                    best = min(best, mujoco.mj_geomDistance(m, d, g, e, cap_m, self._fromto))
        return float(best)

    def feet_against_edges(self) -> list[tuple[str, str]]:
        """(foot body, plate) pairs in contact now with the foot's centre below the plate's
        top: a foot struck against an edge's face or its underside."""
        m, d = self.plant.model, self.plant.data
        feet, top = self._foot_set, self._edge_top
        out = []
        for c in d.contact[: d.ncon]:
            for foot, plate in ((int(c.geom1), int(c.geom2)), (int(c.geom2), int(c.geom1))):
                if foot in feet and plate in top and d.geom_xpos[foot][2] < top[plate]:
                    out.append((m.body(m.geom_bodyid[foot]).name, m.geom(plate).name))
        return out


def _borders(m: mujoco.MjModel, g: int, manway: Manway) -> bool:
    """A tray box whose footprint touches the manway rectangle (shares part of an edge)."""
    centre = manway.to_local(m.geom_pos[g][:2])
    half = m.geom_size[g][:2]
    gap = np.maximum(0.0, np.abs(centre) - half - 0.5 * np.array([manway.size_x, manway.size_y]))
    return bool(np.hypot(*gap) < 1e-6)
