"""Tests of sim_bridge.household (procedural household objects) and its use through sim_bridge.objects."""
from __future__ import annotations

import collections
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p
import pytest
from scipy.spatial import ConvexHull

from sim_bridge.hard_sets import LIGHT_BALL, write_light_ball_pile
from sim_bridge.household import (CATEGORIES, NOVEL_CATEGORIES, SEEN_CATEGORIES, household_object, household_split,
                                  instance_key, instance_keys, object_files, parse_key, urdf_path,
                                  write_object)
from sim_bridge.household.check import DropResult, drop_check
from sim_bridge.household.cli import build_keys, build_with_ray, main
from sim_bridge.household.mesh import Mesh, cylinder, mass_properties, mesh_problems, rounded_box
from sim_bridge.objects import LATERAL_FRICTION, ObjectCatalog, rest_width, spawn_object
from sim_bridge.scene import SceneConfig, populate_scene, reset_world

GRIPPER_OPENING = 0.08  # m, the Panda's
# rays off the mesh's vertices: beside the axis of revolution, between two of the 40 or 48 segments
OFF_AXIS = 0.0011
RADIAL = np.array([np.cos(0.031), np.sin(0.031), 0.0])


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("household_cache")


@pytest.fixture(scope="module")
def dropped(cache: Path) -> dict[str, tuple[bool, DropResult]]:
    """Instance 0 of every category, spawned through spawn_object into an empty cache and dropped on a plane:
    key -> (its URDF existed before the spawn, the drop's result)."""
    catalog = ObjectCatalog.from_source("household", "all", num_household_per_category=1, household_dir=cache)
    results = {}
    for spec in catalog.specs:
        existed = spec.urdf_path is not None and spec.urdf_path.is_file()
        results[spec.key] = (existed, drop_check(spec, seconds=3.0))
    return results


def _surface_points(mesh: Mesh, count: int, seed: int = 0, with_normals: bool = False) -> Any:
    """Points spread evenly over the surface (and the outward unit normals there)."""
    a, b, c = (mesh.vertices[mesh.faces[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    rng = np.random.default_rng(seed)
    face = rng.choice(len(area), size=count, p=area / area.sum())
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    points = a[face] + u[:, None] * (b[face] - a[face]) + v[:, None] * (c[face] - a[face])
    return (points, cross[face] / (2.0 * area[face, None])) if with_normals else points


def _slab_widths(mesh: Mesh, band: float = 0.02) -> list[float]:
    """Extents of the object along a closing direction within every slab ``band`` wide across it (the jaws must span
    everything in the slab): closing horizontally in 12 directions, or vertically."""
    pts = _surface_points(mesh, 6000)
    widths = []
    for angle in np.linspace(0.0, np.pi, 12, endpoint=False):
        d = np.array([np.cos(angle), np.sin(angle), 0.0])
        e = np.array([-np.sin(angle), np.cos(angle), 0.0])
        for closing, across in ((d, e), (np.array([0.0, 0.0, 1.0]), d)):
            s, c = pts @ across, pts @ closing
            for start in np.arange(s.min(), s.max() - band / 2.0, band / 2.0):
                inside = (s >= start) & (s < start + band)
                if inside.sum() >= 30:
                    widths.append(float(c[inside].max() - c[inside].min()))
    return widths


def _ray_hits(mesh: Mesh, origin: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distances along a ray to every triangle it crosses (sorted), and those triangles' unit normals."""
    v0, v1, v2 = (mesh.vertices[mesh.faces[:, k]] for k in range(3))
    e1, e2 = v1 - v0, v2 - v0
    pvec = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    det = np.where(np.abs(det) < 1e-18, np.nan, det)
    tvec = origin - v0
    u = np.einsum("ij,ij->i", tvec, pvec) / det
    qvec = np.cross(tvec, e1)
    v = (qvec @ direction) / det
    t = np.einsum("ij,ij->i", e2, qvec) / det
    hit = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
    order = np.argsort(t[hit])
    normals = np.cross(e1, e2)[hit][order]
    return t[hit][order], normals / np.linalg.norm(normals, axis=1, keepdims=True)


def test_mesh_checks_find_holes_and_flipped_shells_and_volumes_are_exact() -> None:
    box = rounded_box((0.1, 0.06, 0.02))
    assert mesh_problems(box) == []
    props = mass_properties(box)
    assert props.volume == pytest.approx(1.2e-4)
    np.testing.assert_allclose(np.diag(props.inertia), 1.2e-4 * np.array([0.0040, 0.0104, 0.0136]) / 12.0)
    assert any("holes" in m for m in mesh_problems(Mesh(box.vertices, box.faces[1:])))
    assert any("inside out" in m for m in mesh_problems(Mesh(box.vertices, box.faces[:, ::-1])))
    cyl = mass_properties(cylinder(0.03, 0.1, 256))
    assert cyl.volume == pytest.approx(np.pi * 0.03 ** 2 * 0.1, rel=1e-3)
    assert cyl.centroid == pytest.approx([0.0, 0.0, 0.05], abs=1e-9)


@pytest.mark.parametrize("category", list(CATEGORIES))
def test_every_category_is_a_closed_graspable_solid_within_the_size_ranges(category: str) -> None:
    spec = CATEGORIES[category]
    variants = set()
    for index in range(4):
        obj = household_object(instance_key(category, index))
        variants.add(obj.variant)
        assert mesh_problems(obj.mesh) == [], obj.key
        assert obj.volume > 0 and obj.mass == pytest.approx(np.clip(obj.mass, 0.02, 0.8))
        density = obj.mass / obj.volume
        assert obj.mass in (0.02, 0.8) or spec.density[0] <= density <= spec.density[1]
        assert spec.friction[0] <= obj.friction <= spec.friction[1] and 0.4 <= obj.friction <= 1.0
        lo, hi = obj.mesh.bounds()
        assert lo[2] == pytest.approx(0.0, abs=1e-12) and np.allclose((lo + hi)[:2], 0.0, atol=1e-9)
        assert 0.005 < (hi - lo).max() <= 0.25, obj.key
        assert np.all(np.linalg.eigvalsh(obj.inertia) > 0)
        widths = _slab_widths(obj.mesh)
        assert any(0.01 <= w <= 0.07 for w in widths), (obj.key, min(widths))
    assert len(variants) >= 1


@pytest.mark.parametrize("category", ["bowl", "plate"])
def test_bowls_and_plates_are_hollow_with_walls_3_to_6_mm(category: str) -> None:
    for index in range(3):
        mesh = household_object(instance_key(category, index)).mesh
        height = mesh.extents()[2]
        down, _ = _ray_hits(mesh, np.array([OFF_AXIS, OFF_AXIS / 2.0, 1.0]), np.array([0.0, 0.0, -1.0]))
        assert len(down) == 2  # the inner bottom, then the outer bottom
        inner_bottom = 1.0 - down[0]
        assert 0.003 <= inner_bottom <= 0.01 and inner_bottom < 0.5 * height
        out, normals = _ray_hits(mesh, np.array([0.0, 0.0, 0.7 * height]), RADIAL)
        assert len(out) == 2  # the inner wall, then the outer wall
        thickness = (out[1] - out[0]) * abs(normals[1] @ RADIAL)  # along the wall's normal
        assert 0.0028 <= thickness <= 0.0063, (category, index, thickness)


def test_household_objects_dropped_on_a_plane_rest_without_sinking(dropped: dict) -> None:
    assert {parse_key(k)[0] for k in dropped} == set(CATEGORIES)
    for key, (_, result) in dropped.items():
        assert result.speed < 0.01 and result.angular_speed < 0.1, (key, result)
        assert result.lowest >= -0.002, (key, result)


def test_spawn_object_generates_the_missing_files_with_the_urdf_mass_friction_and_inertia(cache: Path,
                                                                                          dropped: dict) -> None:
    assert not any(existed for existed, _ in dropped.values())
    key = instance_key("hammer", 0)
    path = urdf_path(cache, key)
    assert path.is_file() and {f.name for f in path.parent.iterdir()} == {
        "model.urdf", "visual.obj", "visual.mtl", "texture.png", "collision.obj"}
    obj = household_object(key)
    client = p.connect(p.DIRECT)
    try:
        catalog = ObjectCatalog.from_source("household", "all", num_household_per_category=1, household_dir=cache)
        spec = next(s for s in catalog.specs if s.key == key)
        body = spawn_object(client, spec, [0.0, 0.0, 0.5])
        info = p.getDynamicsInfo(body, -1, physicsClientId=client)
        assert info[0] == pytest.approx(obj.mass, rel=1e-5)
        assert info[1] == pytest.approx(obj.friction)
        np.testing.assert_allclose(sorted(info[2]), np.linalg.eigvalsh(obj.inertia), rtol=1e-4)
        np.testing.assert_allclose(info[3], obj.centroid, atol=2e-6)
        half = spawn_object(client, replace(spec, scale=0.5), [0.0, 1.0, 0.5])
        np.testing.assert_allclose(p.getDynamicsInfo(half, -1, physicsClientId=client)[2], np.asarray(info[2]) / 4.0,
                                   rtol=1e-6)
    finally:
        p.disconnect(client)


def _collision_hulls(path: Path) -> list[np.ndarray]:
    """Half-space equations (K, 4) of each 'o' group of a collision OBJ."""
    groups: list[list[list[float]]] = []
    for line in path.read_text().splitlines():
        if line.startswith("o "):
            groups.append([])
        elif line.startswith("v "):
            groups[-1].append([float(x) for x in line.split()[1:4]])
    return [ConvexHull(np.asarray(g)).equations for g in groups]


@pytest.mark.parametrize("category", ["bowl", "plate", "cup"])
def test_the_collision_shape_keeps_the_cavity(cache: Path, dropped: dict, category: str) -> None:
    key = instance_key(category, 0)
    mesh = household_object(key).mesh
    inner_bottom = 1.0 - _ray_hits(mesh, np.array([OFF_AXIS, OFF_AXIS / 2.0, 1.0]), np.array([0.0, 0.0, -1.0]))[0][0]
    # points 6 mm off the visual surface (into the cavity, or out into the air) lie outside the collision hulls
    points, normals = _surface_points(mesh, 3000, with_normals=True)
    off = points + 0.006 * normals
    inside = np.zeros(len(off), dtype=bool)
    for equations in _collision_hulls(urdf_path(cache, key).parent / "collision.obj"):
        inside |= (off @ equations[:, :3].T + equations[:, 3]).max(axis=1) <= 0.0
    assert inside.mean() < 0.02, (key, inside.mean())
    # a marble dropped into it lands on the inside bottom
    client = p.connect(p.DIRECT)
    try:
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=client)
        p.loadURDF(str(urdf_path(cache, key)), useFixedBase=True, physicsClientId=client)
        radius = 0.008
        marble = p.createMultiBody(0.005, p.createCollisionShape(p.GEOM_SPHERE, radius=radius,
                                                                 physicsClientId=client),
                                   basePosition=[0.0, 0.0, mesh.extents()[2] + 0.02], physicsClientId=client)
        for _ in range(240):
            p.stepSimulation(physicsClientId=client)
        z = p.getBasePositionAndOrientation(marble, physicsClientId=client)[0][2]
    finally:
        p.disconnect(client)
    assert inner_bottom + radius - 0.002 < z < inner_bottom + radius + 0.006, (key, z, inner_bottom)


def test_files_are_byte_identical_in_another_process_and_when_built_again(cache: Path, dropped: dict,
                                                                          tmp_path: Path) -> None:
    keys = [instance_key("cup", 0), instance_key("fork", 0)]
    results = build_keys(keys, tmp_path, workers=2)
    assert sorted(r.key for r in results) == keys and all(r.generated for r in results)
    assert build_keys(keys, tmp_path, workers=2) == []  # cached now
    for key in keys:
        fresh = object_files(key).files
        for name, data in fresh.items():
            assert (urdf_path(tmp_path, key).parent / name).read_bytes() == data, (key, name)
            assert (urdf_path(cache, key).parent / name).read_bytes() == data, (key, name)


def test_processes_racing_on_an_object_leave_one_complete_folder(tmp_path: Path) -> None:
    key = instance_key("book", 0)
    results = build_keys([key, key, key, key], tmp_path, workers=2)
    assert len(results) == 4 and {r.urdf for r in results} == {urdf_path(tmp_path, key)}
    folder = urdf_path(tmp_path, key).parent
    assert [f.name for f in folder.parent.iterdir()] == [folder.name]  # no temporary folder left behind
    built = object_files(key)
    assert write_object(tmp_path, built) == urdf_path(tmp_path, key)  # a late writer keeps the folder there
    assert {f.name: f.read_bytes() for f in folder.iterdir()} == built.files


def test_ray_tasks_write_the_same_bytes_as_the_pool(cache: Path, dropped: dict, tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    keys = [instance_key("cup", 0), instance_key("fork", 0)]
    ray.init(num_cpus=1, include_dashboard=False, logging_level="ERROR")
    try:
        results = build_with_ray(keys, tmp_path, "local")
    finally:
        ray.shutdown()
    assert sorted(r.key for r in results) == keys
    for key in keys:
        for name in ("model.urdf", "visual.obj", "visual.mtl", "texture.png", "collision.obj"):
            assert (urdf_path(tmp_path, key).parent / name).read_bytes() == \
                (urdf_path(cache, key).parent / name).read_bytes(), (key, name)


def test_ray_missing_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                     capsys: pytest.CaptureFixture) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # what an environment without Ray looks like to `import ray`
    args = ["build", "--ray", "local", "--categories", "box", "--per-category", "1", "--root", str(tmp_path)]
    assert main(args) == 2
    assert "pip install 'graspseg_ros[ray]'" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_splits_are_stable_and_novel_categories_are_held_out() -> None:
    expected = {"household/bowl/0000": "train", "household/plate/0005": "val", "household/fork/0001": "val",
                "household/fork/0004": "test", "household/book/0002": "test", "household/mug/0000": "novel",
                "household/toy/0007": "novel"}
    assert {k: household_split(k) for k in expected} == expected
    by_split = {s: ObjectCatalog.from_source("household", s) for s in ("train", "val", "test", "novel")}
    for split, catalog in by_split.items():
        categories = {parse_key(spec.key)[0] for spec in catalog.specs}
        assert all(spec.split == split for spec in catalog.specs)
        if split == "novel":
            assert categories == set(NOVEL_CATEGORIES) and len(catalog) == 40 * len(NOVEL_CATEGORIES)
        else:
            assert categories <= set(SEEN_CATEGORIES) and not categories & set(NOVEL_CATEGORIES)
    keys = [{s.key for s in c.specs} for c in by_split.values()]
    assert sum(map(len, keys)) == len(set().union(*keys)) == len(ObjectCatalog.from_source("household", "all"))
    counts = collections.Counter(household_split(k) for k in instance_keys(40) if parse_key(k)[0] in SEEN_CATEGORIES)
    assert abs(counts["train"] / sum(counts.values()) - 0.7) < 0.05
    with pytest.raises(ValueError, match="no objects in split 'novel'"):
        ObjectCatalog.from_source("mixed", "novel")
    mixed, household = ObjectCatalog.from_source("mixed", "all"), ObjectCatalog.from_source("household", "all")
    combined = ObjectCatalog.from_source("mixed_household", "all")
    assert [s.key for s in combined.specs] == [s.key for s in mixed.specs] + [s.key for s in household.specs]


def test_rest_width_comes_from_the_mesh_without_writing_files(tmp_path: Path) -> None:
    catalog = ObjectCatalog.from_source("household", "all", num_household_per_category=2, household_dir=tmp_path)
    plate = next(s for s in catalog.specs if s.key == "household/plate/0001")
    assert rest_width(plate) == pytest.approx(sorted(household_object(plate.key).mesh.extents())[1])
    assert rest_width(plate) > GRIPPER_OPENING  # a plate lies too wide for a top-down grasp
    narrow = catalog.resting_within(GRIPPER_OPENING)
    assert "household/plate/0001" not in {s.key for s in narrow.specs} and len(narrow) > len(catalog) // 2
    assert list(tmp_path.iterdir()) == []


def test_export_writes_a_plain_urdf_folder_for_the_dir_source(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    dest = tmp_path / "export"
    args = ["export", str(dest), "--split", "test", "--per-category", "8", "--categories", "box,book,fork",
            "--root", str(tmp_path / "cache"), "--workers", "1"]
    assert main(args) == 0
    wanted = [k for k in instance_keys(8, "test") if parse_key(k)[0] in ("box", "book", "fork")]
    catalog = ObjectCatalog.from_source("dir", "all", objects_dir=dest)
    assert sorted(s.key for s in catalog.specs) == sorted(f"dir/{k[len('household/'):]}/model.urdf" for k in wanted)
    client = p.connect(p.DIRECT)
    try:
        body = spawn_object(client, catalog.specs[0], [0.0, 0.0, 0.2])
        lateral = p.getDynamicsInfo(body, -1, physicsClientId=client)[1]
    finally:
        p.disconnect(client)
    key = "household/" + catalog.specs[0].key[len("dir/"):-len("/model.urdf")]
    assert lateral == pytest.approx(household_object(key).friction)
    assert f"{len(wanted)} objects" in capsys.readouterr().out


def test_list_prints_the_counts_per_split(capsys: pytest.CaptureFixture) -> None:
    assert main(["list", "--per-category", "5"]) == 0
    rows = {line.split()[0]: line.split() for line in capsys.readouterr().out.splitlines()}
    assert rows["mug"][1:] == ["novel", "0", "0", "0", "5"]
    assert sum(int(v) for v in rows["bowl"][2:]) == 5 and rows["bowl"][5] == "0"
    assert rows["total"][1:5] == [str(sum(household_split(k) == s for k in instance_keys(5)))
                                  for s in ("train", "val", "test", "novel")]


def test_bad_keys_and_arguments_raise_clear_errors(tmp_path: Path) -> None:
    for bad in ("household/teapot/0001", "household/bowl/1", "primitives/0001", "household/bowl/00001"):
        with pytest.raises(ValueError, match="household"):
            household_object(bad)
    with pytest.raises(ValueError, match="unknown household category 'teapot'"):
        instance_key("teapot", 0)
    with pytest.raises(ValueError, match="0..9999"):
        instance_key("bowl", 10000)
    with pytest.raises(ValueError, match="num_household_per_category"):
        ObjectCatalog.from_source("household", "all", num_household_per_category=-1)
    with pytest.raises(ValueError, match="split 'holdout'"):
        instance_keys(3, "holdout")
    assert main(["build", "--categories", "teapot", "--root", str(tmp_path)]) == 2


def test_urdf_friction_is_kept_where_declared_and_defaults_elsewhere(tmp_path: Path) -> None:
    write_light_ball_pile(tmp_path, boxes=2)
    catalog = ObjectCatalog.from_source("dir", "all", objects_dir=tmp_path)
    random_urdf = ObjectCatalog.from_source("random_urdfs", "all").specs[0]  # declares a generic 1.0
    client = p.connect(p.DIRECT)
    try:
        friction = {}
        for spec in list(catalog.specs) + [random_urdf]:
            body = spawn_object(client, spec, [0.0, 0.0, 1.0 + len(friction)])
            friction[spec.key] = p.getDynamicsInfo(body, -1, physicsClientId=client)[1]
    finally:
        p.disconnect(client)
    assert friction["dir/light_ball.urdf"] == pytest.approx(LIGHT_BALL["friction"])
    assert friction["dir/box00.urdf"] == pytest.approx(LATERAL_FRICTION)
    assert friction[random_urdf.key] == pytest.approx(LATERAL_FRICTION)


def test_a_pile_of_novel_household_objects_lands_on_the_table(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("GRASPSEG_HOUSEHOLD_DIR", str(tmp_path))
    client = p.connect(p.DIRECT)
    try:
        reset_world(client)
        objects = populate_scene(client, SceneConfig(num_objects=4, seed=3, source="household", split="novel"))
    finally:
        p.disconnect(client)
    assert len(objects) >= 3
    assert {parse_key(o.spec.key)[0] for o in objects} <= set(NOVEL_CATEGORIES)
    assert all(urdf_path(tmp_path, o.spec.key).is_file() for o in objects)
