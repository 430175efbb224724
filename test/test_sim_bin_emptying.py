"""Objects that come to rest in the bin leave the world and are still reported there; objects on the table stay."""
from __future__ import annotations

import numpy as np
import pybullet as p

from graspseg_ros.tasks.declutter.rules import census
from sim_bridge.bin_rest import BinRestRule, in_bin_footprint
from sim_bridge.scene import BinConfig, SceneConfig
from sim_bridge.simulation import SimConfig, Simulation

SCENE = SceneConfig(scene_type="packed", num_objects=3, seed=3, source="primitives", split="train")


def drop_into_bin(sim: Simulation, label: int) -> None:
    body = next(o.body_id for o in sim.objects if o.label == label)
    cx, cy = sim.config.bin.center_xy
    p.resetBasePositionAndOrientation(body, [cx, cy, -0.05], [0.0, 0.0, 0.0, 1.0], physicsClientId=sim.client)
    p.changeDynamics(body, -1, activationState=p.ACTIVATION_STATE_WAKE_UP, physicsClientId=sim.client)


def test_an_object_at_rest_in_the_bin_leaves_the_world_and_is_reported_where_it_lay():
    with Simulation(SimConfig(scene=SCENE)) as sim:
        dropped = sim.objects[0].label
        bodies = p.getNumBodies(physicsClientId=sim.client)
        drop_into_bin(sim, dropped)
        sim.step(60)
        assert dropped in {o.label for o in sim.objects}, "taken out while still falling"
        sim.step(3 * 240)
        assert dropped not in {o.label for o in sim.objects}
        assert p.getNumBodies(physicsClientId=sim.client) == bodies - 1
        states = {s.label: s for s in sim.object_states()}
        assert set(states) == {o.label for o in sim.objects} | {dropped}
        where = census(list(states), np.array([s.position for s in states.values()]))
        assert where.in_bin == (dropped,) and len(where.on_table) == 2
        floor = sim.config.bin.floor_z
        assert floor - 0.01 < states[dropped].position[2] < floor + 0.1
        cap = sim.capture()  # renders without the body that left
        assert dropped not in set(np.unique(cap.instances).tolist())
        sim.step(2 * 240)  # the table's objects stay, and the emptied one is reported once
        assert len(sim.objects) == 2 and len(sim.object_states()) == 3


def test_the_bin_keeps_its_objects_without_the_setting_and_a_reset_forgets_the_emptied_ones():
    with Simulation(SimConfig(scene=SCENE, empty_bin=False)) as sim:
        drop_into_bin(sim, sim.objects[0].label)
        sim.step(4 * 240)
        assert len(sim.objects) == 3 and not sim.emptied
    with Simulation(SimConfig(scene=SCENE)) as sim:
        drop_into_bin(sim, sim.objects[0].label)
        sim.step(4 * 240)
        assert len(sim.emptied) == 1
        sim.reset(SCENE)
        assert not sim.emptied and len(sim.object_states()) == 3


def test_the_bin_footprint_covers_the_bin_up_to_below_the_release_height_only():
    b, rule = BinConfig(), BinRestRule()
    cx, cy = b.center_xy
    assert in_bin_footprint(np.array([cx, cy, b.floor_z + 0.02]), b, rule)
    assert in_bin_footprint(np.array([cx + b.inner_size[0] / 2 + 0.01, cy, b.floor_z + 0.1]), b, rule)
    assert not in_bin_footprint(np.array([cx + b.inner_size[0] / 2 + 0.05, cy, b.floor_z + 0.1]), b, rule)
    assert not in_bin_footprint(np.array([cx, cy, b.floor_z + rule.height_m + 0.01]), b, rule)
    assert not in_bin_footprint(np.array([0.5, 0.0, 0.02]), b, rule)  # the table
