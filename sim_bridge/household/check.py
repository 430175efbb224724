"""Physical checks of household objects: dropped on a plane, do they come to rest on it without sinking?

``python -m sim_bridge.household check`` runs :func:`drop_check` on every category (a few instances each) and prints
the decomposition time per object; the tests run the same check on one instance per category.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p

from sim_bridge.household.catalog import household_object
from sim_bridge.objects import ObjectSpec, spawn_object

PHYSICS_DT = 1.0 / 240.0
DROP_HEIGHT = 0.01  # m between the lowest point and the plane at release
REST_LINEAR_SPEED = 0.01  # m/s, as the scenes use
REST_ANGULAR_SPEED = 0.1  # rad/s
SINK_TOLERANCE = 0.002  # m


@dataclass(frozen=True)
class DropResult:
    """After ``seconds`` of sim time: speed (m/s), angular speed (rad/s), lowest point of the mesh (m, plane at 0)."""

    key: str
    seconds: float
    speed: float
    angular_speed: float
    lowest: float

    @property
    def at_rest(self) -> bool:
        return self.speed < REST_LINEAR_SPEED and self.angular_speed < REST_ANGULAR_SPEED

    @property
    def sunk(self) -> bool:
        return self.lowest < -SINK_TOLERANCE


def mesh_lowest_point(client: int, body: int, key: str) -> float:
    """z (m) of the lowest vertex of the instance's visual mesh at the body's pose (pybullet's AABBs are padded by
    the collision margin, so they cannot tell a millimetre)."""
    pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
    dyn = p.getDynamicsInfo(body, -1, physicsClientId=client)
    inv_pos, inv_orn = p.invertTransform(dyn[3], dyn[4])
    link_pos, link_orn = p.multiplyTransforms(pos, orn, inv_pos, inv_orn)
    rot = np.asarray(p.getMatrixFromQuaternion(link_orn)).reshape(3, 3)
    return float((household_object(key).mesh.vertices @ rot.T + np.asarray(link_pos))[:, 2].min())


def drop_check(spec: ObjectSpec, seconds: float = 3.0) -> DropResult:
    """Spawn the household object (generating it if need be) in its rest pose ``DROP_HEIGHT`` above a plane in a
    fresh DIRECT client and simulate ``seconds``."""
    client = p.connect(p.DIRECT)
    try:
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=client)
        p.setTimeStep(PHYSICS_DT, physicsClientId=client)
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
        p.createMultiBody(0.0, plane, physicsClientId=client)
        body = spawn_object(client, spec, [0.0, 0.0, DROP_HEIGHT])
        for _ in range(int(round(seconds / PHYSICS_DT))):
            p.stepSimulation(physicsClientId=client)
        linear, angular = p.getBaseVelocity(body, physicsClientId=client)
        return DropResult(spec.key, seconds, float(np.linalg.norm(linear)), float(np.linalg.norm(angular)),
                          mesh_lowest_point(client, body, spec.key))
    finally:
        p.disconnect(client)
