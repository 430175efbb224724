"""Tests of sim_bridge.objects and sim_bridge.scene (pybullet DIRECT, no GUI)."""
from __future__ import annotations

import collections
from pathlib import Path
from typing import Iterator

import numpy as np
import pybullet as p
import pytest

from sim_bridge.hard_sets import write_light_ball_pile
from sim_bridge.objects import (ObjectCatalog, ObjectSpec, PrimitiveParams, body_aabb, box_urdf,
                                primitive_params, rest_width, sphere_urdf, split_of, spawn_object)
from sim_bridge.scene import (SceneConfig, TableConfig, catalog_for, object_poses, populate_scene,
                              populate_scene_detailed, remove_objects, reset_world)


@pytest.fixture()
def client() -> Iterator[int]:
    c = p.connect(p.DIRECT)
    yield c
    p.disconnect(c)


def _scene_poses(config: SceneConfig) -> tuple[list[str], np.ndarray]:
    """Build the scene in a brand-new client; returns (object keys, (N, 7) poses)."""
    c = p.connect(p.DIRECT)
    try:
        reset_world(c)
        objects = populate_scene(c, config)
        poses = np.array([np.concatenate(pq) for pq in object_poses(c, objects)])
        return [o.spec.key for o in objects], poses
    finally:
        p.disconnect(c)


@pytest.mark.parametrize("scene_type", ["pile", "packed"])
def test_same_seed_same_poses_different_seed_differs(scene_type: str) -> None:
    config = SceneConfig(scene_type=scene_type, num_objects=10, seed=11)
    keys_a, poses_a = _scene_poses(config)
    keys_b, poses_b = _scene_poses(config)
    assert keys_a == keys_b and len(keys_a) >= 9
    np.testing.assert_allclose(poses_a, poses_b, atol=1e-6, rtol=0)
    # A client that already held a scene, reset again (what the sim node does), gives the same result too.
    c = p.connect(p.DIRECT)
    try:
        reset_world(c)
        populate_scene(c, SceneConfig(scene_type=scene_type, num_objects=5, seed=99))
        reset_world(c)
        again = populate_scene(c, config)
        poses_again = np.array([np.concatenate(pq) for pq in object_poses(c, again)])
    finally:
        p.disconnect(c)
    np.testing.assert_allclose(poses_again, poses_a, atol=1e-6, rtol=0)
    keys_c, poses_c = _scene_poses(SceneConfig(scene_type=scene_type, num_objects=10, seed=12))
    assert keys_c != keys_a
    # Objects rest on the table (positions above its top, within its footprint).
    assert np.all(poses_a[:, 2] > -0.01) and np.all(np.abs(poses_a[:, 1]) < 0.6)


def test_split_of_is_stable_and_proportional() -> None:
    # Values computed once from SHA-256 (cross-checked with the sha256sum command line tool).
    expected = {"random_urdfs/000": "train", "random_urdfs/002": "val", "random_urdfs/006": "test",
                "random_urdfs/042": "train", "primitives/0002": "val", "primitives/0003": "test",
                "primitives/0137": "test", "dir/mug.urdf": "train"}
    assert {k: split_of(k) for k in expected} == expected
    counts = collections.Counter(split_of(f"key/{i}") for i in range(1000))
    assert abs(counts["train"] / 1000 - 0.7) < 0.05
    assert abs(counts["val"] / 1000 - 0.15) < 0.04 and abs(counts["test"] / 1000 - 0.15) < 0.04
    assert split_of("anything", (0.0, 0.0, 1.0)) == "test"
    with pytest.raises(ValueError):
        split_of("x", (0.5, 0.5, 0.5))


def test_catalog_splits_are_disjoint_and_complete() -> None:
    keys = {split: {s.key for s in ObjectCatalog.from_source("mixed", split).specs} for split in ("train", "val",
                                                                                                 "test")}
    assert not (keys["train"] & keys["val"]) and not (keys["train"] & keys["test"]) and not (keys["val"] & keys["test"])
    everything = {s.key for s in ObjectCatalog.from_source("mixed", "all").specs}
    assert keys["train"] | keys["val"] | keys["test"] == everything
    assert len(everything) == 2000 and "random_urdfs/042" in everything and "primitives/0137" in everything
    urdfs = ObjectCatalog.from_source("random_urdfs", "all", random_urdf_scale=0.5)
    assert all(s.urdf_path is not None and s.urdf_path.is_file() and s.scale == 0.5 for s in urdfs.specs[:5])
    with pytest.raises(ValueError):
        ObjectCatalog.from_source("nonsense")
    with pytest.raises(ValueError):
        ObjectCatalog.from_source("primitives", "training")


def test_catalog_sample_without_replacement() -> None:
    catalog = ObjectCatalog.from_source("primitives", "all", num_primitives=30)
    picked = catalog.sample(np.random.default_rng(0), 30)
    assert len({s.key for s in picked}) == 30
    more = catalog.sample(np.random.default_rng(0), 45)
    assert len(more) == 45 and len({s.key for s in more}) == 30
    assert [s.key for s in catalog.sample(np.random.default_rng(3), 5)] == \
        [s.key for s in catalog.sample(np.random.default_rng(3), 5)]


def test_primitive_params_are_graspable_and_deterministic() -> None:
    params = [primitive_params(i) for i in range(1000)]
    assert params[137] == primitive_params(137)
    assert {pp.shape for pp in params} == {"box", "cylinder", "sphere", "capsule"}
    for pp in params:
        size = np.asarray(pp.full_size())
        assert 0.015 <= size.min() <= 0.07, pp
        assert size.max() <= 0.15 + 1e-9, pp
        assert 0.03 <= pp.mass <= 0.5 and len(pp.rgba) == 4


def test_dir_source_finds_urdfs(tmp_path: Path, client: int) -> None:
    (tmp_path / "sub").mkdir()
    (tmp_path / "a_box.urdf").write_text(box_urdf((0.04,) * 3, name="a"))
    (tmp_path / "sub" / "b_box.urdf").write_text(box_urdf((0.05,) * 3, name="b"))
    (tmp_path / "notes.txt").write_text("not a urdf")
    catalog = ObjectCatalog.from_source("dir", "all", objects_dir=tmp_path)
    assert [s.key for s in catalog.specs] == ["dir/a_box.urdf", "dir/sub/b_box.urdf"]
    assert all(s.source == "dir" and s.split == split_of(s.key) and s.scale == 1.0 for s in catalog.specs)
    reset_world(client)
    body = spawn_object(client, catalog.specs[1], [0.5, 0.0, 0.1], [0, 0, 0, 1])
    lo, hi = body_aabb(client, body)
    assert hi[0] - lo[0] == pytest.approx(0.05, abs=2e-3)
    objects = populate_scene(client, SceneConfig(scene_type="packed", num_objects=2, source="dir", split="all",
                                                 objects_dir=str(tmp_path)))
    assert sorted(o.spec.key for o in objects) == ["dir/a_box.urdf", "dir/sub/b_box.urdf"]
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="no"):
        ObjectCatalog.from_source("dir", "all", objects_dir=empty)
    with pytest.raises(ValueError, match="not a directory"):
        ObjectCatalog.from_source("dir", "all", objects_dir=tmp_path / "a_box.urdf")
    with pytest.raises(ValueError):
        ObjectCatalog.from_source("dir", "all", objects_dir=None)


def _min_pair_distance(client: int, bodies: list[int]) -> float:
    worst = np.inf
    for i, a in enumerate(bodies):
        for b in bodies[i + 1:]:
            for point in p.getClosestPoints(a, b, 0.01, physicsClientId=client):
                worst = min(worst, point[8])
    return float(worst)


def test_packed_30_no_interpenetration_labels_contiguous(client: int) -> None:
    reset_world(client)
    objects = populate_scene(client, SceneConfig(scene_type="packed", num_objects=30, seed=4))
    assert [o.label for o in objects] == list(range(1, len(objects) + 1))
    assert len(objects) >= 29
    assert _min_pair_distance(client, [o.body_id for o in objects]) >= -0.002
    assert len({o.body_id for o in objects}) == len(objects)


def test_packed_100_fits_on_default_table(client: int) -> None:
    reset_world(client)
    result = populate_scene_detailed(client, SceneConfig(scene_type="packed", num_objects=100, seed=7))
    assert len(result.objects) + len(result.dropped) == 100
    assert len(result.objects) >= 97, [s.key for s in result.dropped]
    assert [o.label for o in result.objects] == list(range(1, len(result.objects) + 1))
    xy = np.array([pq[0][:2] for pq in object_poses(client, result.objects)])
    lo, hi = TableConfig().bounds_xy()
    assert np.all(xy >= lo) and np.all(xy <= hi)


def test_packed_100_within_reach_of_the_base(client: int) -> None:
    # unbounded, the packing of 100 objects spreads over the whole table, corners the arm cannot reach included
    reset_world(client)
    result = populate_scene_detailed(client, SceneConfig(scene_type="packed", num_objects=100, seed=7,
                                                         max_reach=0.78))
    assert len(result.objects) >= 97, [s.key for s in result.dropped]
    xy = np.array([pq[0][:2] for pq in object_poses(client, result.objects)])
    assert np.hypot(xy[:, 0], xy[:, 1]).max() <= 0.78 + 0.01  # the base frame sits where the outline centre was
    with pytest.raises(ValueError, match="max_reach"):
        SceneConfig(max_reach=-0.1)


def test_objects_off_the_table_are_removed(client: int) -> None:
    reset_world(client)
    config = SceneConfig(scene_type="pile", num_objects=3, seed=0, spawn_center_xy=(1.6, 0.0),
                         spawn_half_extents=(0.05, 0.05), settle_time=1.0)
    result = populate_scene_detailed(client, config)
    assert result.objects == [] and len(result.dropped) == 3
    assert p.getNumBodies(physicsClientId=client) == 3  # floor, table, bin


def test_remove_objects_and_step_hook(client: int) -> None:
    reset_world(client)
    calls = []
    objects = populate_scene(client, SceneConfig(num_objects=3, settle_time=0.5, source="primitives"),
                             step_hook=lambda: calls.append(1))
    assert len(calls) > 10
    remove_objects(client, objects)
    assert p.getNumBodies(physicsClientId=client) == 3


@pytest.mark.parametrize("bad", [dict(num_objects=0), dict(num_objects=101), dict(scene_type="heap"),
                                 dict(source="ycb"), dict(split="everything"), dict(settle_time=-1.0),
                                 dict(max_rest_width=-0.01), dict(max_rest_width=float("nan"))])
def test_scene_config_validation(bad: dict) -> None:
    with pytest.raises(ValueError):
        SceneConfig(**bad)


def test_box_urdf_is_a_box_of_that_size_and_mass(tmp_path: Path, client: int) -> None:
    path = tmp_path / "b.urdf"
    path.write_text(box_urdf((0.04, 0.08, 0.05), 0.2, "b"))
    body = p.loadURDF(str(path), physicsClientId=client)
    low, high = body_aabb(client, body)
    assert np.allclose(high - low, (0.04, 0.08, 0.05), atol=2e-3)
    mass, _, inertia = p.getDynamicsInfo(body, -1, physicsClientId=client)[:3]
    assert mass == pytest.approx(0.2)
    assert np.allclose(inertia, (0.2 * (0.08 ** 2 + 0.05 ** 2) / 12, 0.2 * (0.04 ** 2 + 0.05 ** 2) / 12,
                                 0.2 * (0.04 ** 2 + 0.08 ** 2) / 12), rtol=1e-3)
    with pytest.raises(ValueError):
        box_urdf((0.04, 0.0, 0.05))


def test_sphere_urdf_is_a_ball_of_that_radius_mass_and_friction(tmp_path: Path, client: int) -> None:
    path = tmp_path / "s.urdf"
    path.write_text(sphere_urdf(0.0175, 0.003, 0.15, "s"))
    body = p.loadURDF(str(path), physicsClientId=client)
    low, high = body_aabb(client, body)
    assert np.allclose(high - low, 0.035, atol=2e-3)
    info = p.getDynamicsInfo(body, -1, physicsClientId=client)
    assert info[0] == pytest.approx(0.003) and info[1] == pytest.approx(0.15)
    with pytest.raises(ValueError):
        sphere_urdf(0.02, 0.0)


def test_the_light_ball_pile_is_the_same_for_a_seed_and_loads_in_a_scene(tmp_path: Path) -> None:
    first = write_light_ball_pile(tmp_path / "a")
    second = write_light_ball_pile(tmp_path / "b")
    assert len(first) == 15 and [f.read_text() for f in first] == [f.read_text() for f in second]
    catalog = ObjectCatalog.from_source("dir", "all", tmp_path / "a")
    assert len(catalog) == 15


def test_rest_width_is_the_middle_side_for_primitives_and_urdfs(tmp_path: Path) -> None:
    box = ObjectSpec("primitives/x", "primitives", "test", None,
                     PrimitiveParams("box", (0.05, 0.015, 0.03), 0.1, (1, 0, 0, 1)), 1.0)
    assert rest_width(box) == pytest.approx(0.06)  # 10 x 3 x 6 cm lies on its 10 x 6 face: 6 cm across
    cylinder = ObjectSpec("primitives/y", "primitives", "test", None,
                          PrimitiveParams("cylinder", (0.02, 0.12), 0.1, (1, 0, 0, 1)), 0.5)
    assert rest_width(cylinder) == pytest.approx(0.02)  # lying on its side: the diameter, at half scale
    path = tmp_path / "cube.urdf"
    path.write_text(box_urdf((0.05,) * 3, name="cube"))
    urdf = ObjectSpec("dir/cube.urdf", "dir", "test", path, None, 2.0)
    assert rest_width(urdf) == pytest.approx(0.10, abs=2e-3)


def test_catalogue_narrowed_to_objects_that_rest_narrow_enough() -> None:
    full = ObjectCatalog.from_source("primitives", "test")
    narrow = full.resting_within(0.05)
    assert 0 < len(narrow) < len(full)
    assert all(rest_width(s) <= 0.05 for s in narrow.specs)
    assert set(narrow.specs) <= set(full.specs)
    with pytest.raises(ValueError, match="no object"):
        full.resting_within(0.001)
    with pytest.raises(ValueError):
        full.resting_within(0.0)
    assert catalog_for(SceneConfig(source="primitives", split="test", max_rest_width=0.05)).specs == narrow.specs
    assert catalog_for(SceneConfig(source="primitives", split="test")).specs == full.specs


def test_scene_with_a_rest_width_limit_draws_only_narrow_objects(client: int) -> None:
    objects = populate_scene(client, SceneConfig(num_objects=8, settle_time=0.3, source="primitives", split="test",
                                                 max_rest_width=0.04))
    assert len(objects) == 8 and all(rest_width(o.spec) <= 0.04 for o in objects)
