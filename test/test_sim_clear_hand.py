"""Objects that stay on the robot's fingers are taken off the hand (what a person does) and leave the scene."""
from __future__ import annotations

import pybullet as p

from sim_bridge.scene import SceneConfig
from sim_bridge.simulation import SimConfig, Simulation

SCENE = SceneConfig(scene_type="packed", num_objects=3, seed=3, source="primitives", split="train")


def test_an_object_on_a_finger_is_taken_off_and_the_others_stay():
    with Simulation(SimConfig(scene=SCENE)) as sim:
        assert sim.clear_hand() == []  # a free hand: nothing is taken
        stuck = sim.objects[0]
        finger = sim.robot._finger_link_indices()[0]
        tip = p.getLinkState(sim.robot.body_id, finger, physicsClientId=sim.client)[0]
        p.resetBasePositionAndOrientation(stuck.body_id, tip, [0.0, 0.0, 0.0, 1.0], physicsClientId=sim.client)
        p.setGravity(0.0, 0.0, 0.0, physicsClientId=sim.client)  # it stays where the finger holds it
        sim.step(2)
        bodies = p.getNumBodies(physicsClientId=sim.client)
        assert sim.clear_hand() == [stuck.spec.key]
        assert p.getNumBodies(physicsClientId=sim.client) == bodies - 1
        assert stuck.label not in {s.label for s in sim.object_states()}  # neither on the table nor in the bin
        assert len(sim.objects) == 2 and sim.clear_hand() == []
