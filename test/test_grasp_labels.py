"""Tests of the floating gripper's grasp trial and the grasp label generator (sim_bridge.floating_gripper,
sim_bridge.datasets.grasp_*) on a one-box world: a 4 x 8 x 5 cm box standing on the table."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pybullet as p
import pytest

from graspseg_ros.camera_model import CameraIntrinsics, matrix_to_quaternion, quaternion_to_matrix
from graspseg_ros.grasping.grasp_maps import CANDIDATE_KINDS, GraspLabels, load_grasp_view, view_grasp_maps
from graspseg_ros.grasping.rectangles import Grasp3D, GraspRectangle, grasp_to_rectangle, rectangle_to_grasp
from graspseg_ros.segmentation.data import list_shards
from sim_bridge.floating_gripper import OUTCOMES, FloatingGripper, GraspTester
from sim_bridge.datasets.grasp_candidates import ANTIPODAL, PERTURBED, RANDOM, object_candidates, raise_above_table
from sim_bridge.datasets.grasp_labels import generate, main
from sim_bridge.datasets.grasp_params import CandidateParams, GenerationParams, GraspSceneRandomization
from sim_bridge.objects import box_urdf
from sim_bridge.scene import reset_world

BOX_HALF = (0.02, 0.04, 0.025)  # m: 4 cm along the box's x (its short axis), 8 cm along y, 5 cm tall
BOX_URDF = box_urdf([2 * h for h in BOX_HALF], 0.2, "box_4x8x5")


def _down_grasp(yaw: float) -> np.ndarray:
    """Quaternion of a straight-down grasp whose jaws close along world (cos yaw, sin yaw, 0)."""
    y = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    return matrix_to_quaternion(np.column_stack([np.cross(y, z), y, z]))


@pytest.fixture()
def box_world():
    client = p.connect(p.DIRECT)
    reset_world(client)
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(BOX_HALF), physicsClientId=client)
    box = p.createMultiBody(0.2, col, -1, [0.5, 0.0, BOX_HALF[2]], physicsClientId=client)
    p.changeDynamics(box, -1, lateralFriction=0.9, physicsClientId=client)
    for _ in range(60):
        p.stepSimulation(physicsClientId=client)
    yield client, box
    p.disconnect(client)


# ------------------------------------------------------------------------------------------------- the trial
def test_floating_gripper_follows_its_target(box_world) -> None:
    client, _ = box_world
    hand = FloatingGripper(client)
    quat = _down_grasp(0.3)
    hand.teleport([0.2, 0.3, 0.3], quat, 0.05)
    pos, orn = hand.tcp_pose()
    np.testing.assert_allclose(pos, [0.2, 0.3, 0.3], atol=1e-6)
    assert abs(abs(float(np.dot(orn, quat))) - 1.0) < 1e-6
    assert hand.opening() == pytest.approx(0.05, abs=1e-6)
    hand.move_to([0.2, 0.3, 0.2], quat, 0.5)
    hand.step(24)
    np.testing.assert_allclose(hand.tcp_pose()[0], [0.2, 0.3, 0.2], atol=2e-3)  # held against gravity
    hand.close(0.5)
    assert hand.opening() < 1e-3  # nothing between the jaws


def test_trial_across_the_narrow_side_succeeds_and_restores_the_world(box_world) -> None:
    client, box = box_world
    before = p.getBasePositionAndOrientation(box, physicsClientId=client)
    tester = GraspTester(client)
    result = tester.test([0.5, 0.0, 0.03], _down_grasp(0.0), 0.06, box)
    assert result.success and result.outcome == "success" and result.held_body == box
    assert result.final_width == pytest.approx(0.04, abs=4e-3)  # the jaws stopped on the 4 cm side
    assert result.target_rise > 0.12
    after = p.getBasePositionAndOrientation(box, physicsClientId=client)
    np.testing.assert_allclose(after[0], before[0], atol=1e-9)
    np.testing.assert_allclose(after[1], before[1], atol=1e-9)
    tester.close()


def test_trial_across_the_long_side_and_on_the_empty_table_fail(box_world) -> None:
    client, box = box_world
    tester = GraspTester(client)
    long_side = tester.test([0.5, 0.0, 0.03], _down_grasp(math.pi / 2), 0.08, box)
    assert not long_side.success and long_side.outcome == "fingers_on_target"
    empty = tester.test([0.3, 0.3, 0.015], _down_grasp(0.0), 0.08, None)
    assert not empty.success and empty.outcome == "empty" and empty.held_body == -1
    missed = tester.test([0.3, 0.3, 0.015], _down_grasp(0.0), 0.08, box)
    assert not missed.success and missed.outcome == "empty"
    blocked = tester.test([0.5, 0.0, 0.10 - 0.07], _down_grasp(0.0), 0.06, box)  # fine: pre-grasp is clear
    assert blocked.success
    assert tester.trials == 4 and tester.steps > 0
    with pytest.raises(ValueError, match="opening"):
        tester.test([0.5, 0.0, 0.03], _down_grasp(0.0), 0.2, box)
    tester.close()


def test_raise_above_table_keeps_the_fingertips_clear() -> None:
    quat = _down_grasp(0.0)
    low = raise_above_table(np.array([0.5, 0.0, 0.0]), quat, 0.06, 0.002)
    assert low[2] == pytest.approx(0.0088 + 0.002, abs=1e-4)  # straight down: tips 8.8 mm past the TCP
    high = np.array([0.5, 0.0, 0.05])
    np.testing.assert_array_equal(raise_above_table(high, quat, 0.06, 0.002), high)


def test_random_candidates_top_an_object_up_to_its_minimum(box_world) -> None:
    client, box = box_world

    def kinds(**kw) -> tuple[list, list[int]]:
        params = CandidateParams(antipodal_per_object=3, perturbed_per_object=1, random_per_object=1,
                                 proposals_per_object=64, **kw)
        found = object_candidates(client, box, 1, np.random.default_rng(5), params, 0.08)
        return found, [c.kind for c in found]

    plain, plain_kinds = kinds()
    assert plain_kinds == [ANTIPODAL] * 3 + [PERTURBED, RANDOM]
    topped, topped_kinds = kinds(min_trials_per_object=20)
    assert topped_kinds == [ANTIPODAL] * 3 + [PERTURBED] + [RANDOM] * 16
    # the top-up only adds: the candidates without it come first, unchanged (the random stream stays aligned)
    for a, b in zip(plain, topped):
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.quaternion, b.quaternion)
    # a minimum below what the kinds give anyway changes nothing
    assert kinds(min_trials_per_object=4)[1] == plain_kinds
    # it is bounded by the proposals that hit the object and are not antipodal candidates already
    assert kinds(min_trials_per_object=1000)[1].count(RANDOM) <= 64 - 3


# ------------------------------------------------------------------------------------------------- the generator
def _settings(objects_dir: Path) -> dict:
    return dict(num_scenes=2, views_per_scene=2, width=160, height=120, seed=3, shard_size=2, split="all",
                source="dir", objects_dir=str(objects_dir),
                randomization=GraspSceneRandomization(num_objects=(1, 1), pile_probability=0.0,
                                                      object_scale=(1.0, 1.0), settle_time=0.5),
                candidates=CandidateParams(antipodal_per_object=8, perturbed_per_object=4, random_per_object=6),
                progress=False)


@pytest.fixture(scope="module")
def box_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("box_objects")
    (folder / "box.urdf").write_text(BOX_URDF)
    return folder


@pytest.fixture(scope="module")
def labelled(tmp_path_factory: pytest.TempPathFactory, box_dir: Path) -> Path:
    out = tmp_path_factory.mktemp("grasps") / "train"
    report = generate(out, workers=1, **_settings(box_dir))
    assert (report.shards_written, report.shards_skipped, report.shards_left) == (2, 0, 0)
    assert report.counts["trials"] == report.totals["trials"] > 0 and report.per_second("trials") > 0
    return out


def _views(folder: Path) -> list:
    return [load_grasp_view(path, i) for path, n in list_shards(folder) for i in range(n)]


def _world_trials(folder: Path) -> list[dict]:
    """One record per (scene, trial): world TCP recovered from the image rectangle, closing / approach axes, the
    box's centre and axes, kind, success, outcome."""
    seen: dict[tuple[int, int], dict] = {}
    for gv in _views(folder):
        view, labels = gv.view, gv.labels
        R_wc = quaternion_to_matrix(view.camera_pose[3:])
        R_box = quaternion_to_matrix(gv.object_poses[0, 3:])
        for k in range(len(labels)):
            key = (view.scene_id, int(labels.trial_ids[k]))
            R = R_wc @ quaternion_to_matrix(labels.poses[k, 3:])
            # 2D -> 3D: the rectangle and the TCP's depth back to the camera frame, then to the world
            grasp = rectangle_to_grasp(GraspRectangle.from_array(labels.rectangles[k]), float(labels.poses[k, 2]),
                                       view.intrinsics, approach=quaternion_to_matrix(labels.poses[k, 3:])[:, 2])
            tcp = R_wc @ grasp.position + view.camera_pose[:3]
            seen.setdefault(key, {"tcp": tcp, "box_centre": gv.object_poses[0, :3],
                                  "closing": R[:, 1], "approach": R[:, 2], "box_x": R_box[:, 0],
                                  "box_y": R_box[:, 1], "kind": CANDIDATE_KINDS[labels.kinds[k]],
                                  "success": bool(labels.success[k]), "outcome": OUTCOMES[labels.outcomes[k]]})
    return list(seen.values())


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two undirected axes, degrees (0..90)."""
    return math.degrees(math.acos(min(1.0, abs(float(np.dot(a, b))) / (np.linalg.norm(a) * np.linalg.norm(b)))))


def test_successes_close_across_the_narrow_side(labelled: Path) -> None:
    trials = _world_trials(labelled)
    antipodal = [t for t in trials if t["kind"] == "antipodal"]
    assert len(antipodal) >= 12
    # the sampler only proposes jaws that close on two faces within the 20-degree friction cone: the long faces
    assert all(_angle_deg(t["closing"], t["box_x"]) <= 21.0 for t in antipodal)
    assert np.mean([t["success"] for t in antipodal]) >= 0.8
    successes = [t for t in trials if t["success"]]
    narrow = [_angle_deg(t["closing"], t["box_x"]) <= 20.0 for t in successes]
    assert np.mean(narrow) >= 0.7
    # across the 8 cm side (closing axis within 30 degrees of the long axis) nothing is ever held
    across_long = [t for t in trials if _angle_deg(t["closing"], t["box_y"]) <= 30.0]
    assert not any(t["success"] for t in across_long)
    assert all(_angle_deg(t["approach"], np.array([0.0, 0.0, 1.0])) <= 20.5 for t in trials)
    # the TCPs recovered from the image rectangles sit where the sim put them: centred between the box's long faces
    for t in antipodal:
        offset = t["tcp"] - t["box_centre"]
        assert abs(float(offset @ t["box_x"])) < 2e-3
        assert abs(float(offset @ t["box_y"])) < BOX_HALF[1] and 0.0 < t["tcp"][2] < 2 * BOX_HALF[2]


def test_stored_labels_are_consistent(labelled: Path) -> None:
    intr = CameraIntrinsics.realsense_d435(160, 120)
    total = 0
    for gv in _views(labelled):
        view, labels = gv.view, gv.labels
        assert gv.object_poses.shape == (1, 7)
        assert view.intrinsics == intr and view.depth.shape == (120, 160)
        assert len(labels) > 0
        total += len(labels)
        for k in range(len(labels)):
            rect = GraspRectangle.from_array(labels.rectangles[k])
            assert -0.5 <= rect.u < 159.5 and -0.5 <= rect.v < 119.5
            assert -math.pi / 2 <= rect.angle < math.pi / 2
            grasp = Grasp3D(labels.poses[k, :3], labels.poses[k, 3:], float(labels.widths_m[k]))
            again = grasp_to_rectangle(grasp, intr)
            np.testing.assert_allclose(again.as_array(), rect.as_array(), atol=2e-3)
            # 2D -> 3D against the sim's ground truth: the rectangle and the TCP depth give the grasp back
            back = rectangle_to_grasp(rect, float(grasp.position[2]), intr, approach=grasp.rotation()[:, 2])
            np.testing.assert_allclose(back.position, grasp.position, atol=1e-3)
            assert back.width == pytest.approx(grasp.width, abs=3e-3)
            assert abs(float(back.rotation()[:, 1] @ grasp.rotation()[:, 1])) > 0.999
            if labels.visible[k]:
                assert view.instances[int(round(rect.v)), int(round(rect.u))] == labels.labels[k]
        assert set(labels.labels.tolist()) <= {1}
        maps = view_grasp_maps(labels, view.depth.shape, visible_only=False)
        assert (maps.quality.max() > 0) == bool(labels.success.any())
    assert total > 0


def test_manifest_counts(labelled: Path) -> None:
    info = json.loads((labelled / "manifest.json").read_text())
    assert info["complete"]
    assert info["num_views"] == 4 and [s["file"] for s in info["shards"]] == ["shard_00000.npz", "shard_00001.npz"]
    totals = info["totals"]
    assert totals["scenes"] == 2 and totals["views"] == 4 and totals["objects"] == 2
    assert totals["trials"] == sum(v["trials"] for v in totals["by_kind"].values())
    assert totals["successes"] == totals["by_outcome"]["success"] > 0
    assert sum(totals["by_outcome"].values()) == totals["trials"]
    assert info["objects"]["keys"] == ["dir/box.urdf"]
    assert info["runs"] and info["runs"][0]["trials_per_hour"] > 0


def _shard_bytes(folder: Path) -> dict[str, bytes]:
    return {q.name: q.read_bytes() for q in sorted(folder.glob("shard_*.npz"))}


def test_same_seed_identical_files_whatever_the_workers(labelled: Path, box_dir: Path, tmp_path: Path) -> None:
    report = generate(tmp_path / "again", workers=2, **_settings(box_dir))
    assert report.shards_written == 2
    assert _shard_bytes(tmp_path / "again") == _shard_bytes(labelled)


def test_resume_skips_finished_shards(labelled: Path, box_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "resume"
    out.mkdir()
    for name, data in _shard_bytes(labelled).items():
        (out / name).write_bytes(data)
    again = generate(out, workers=1, **_settings(box_dir))
    assert (again.shards_written, again.shards_skipped, again.counts) == (0, 2, {})
    (out / "shard_00001.npz").unlink()
    partial = generate(out, workers=1, **_settings(box_dir))
    assert (partial.shards_written, partial.shards_skipped) == (1, 1)
    assert _shard_bytes(out) == _shard_bytes(labelled)
    assert json.loads((out / "manifest.json").read_text())["totals"] == \
        json.loads((labelled / "manifest.json").read_text())["totals"]
    with pytest.raises(ValueError, match="other parameters"):
        generate(out, workers=1, **dict(_settings(box_dir), seed=99))


def test_time_limit_leaves_the_rest_for_a_resume(box_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "limited"
    report = generate(out, workers=1, max_minutes=1e-6, **_settings(box_dir))
    assert (report.shards_written, report.shards_left) == (0, 2)
    info = json.loads((out / "manifest.json").read_text())
    assert not info["complete"] and info["shards"] == []


def test_bad_parameters_raise(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="multiple of views_per_scene"):
        GenerationParams(num_scenes=2, views_per_scene=3, shard_size=4)
    with pytest.raises(ValueError, match="objects_dir"):
        GenerationParams(num_scenes=2, source="dir")
    with pytest.raises(ValueError, match="num_objects"):
        GraspSceneRandomization(num_objects=(0, 3))
    with pytest.raises(ValueError, match="friction_cone_deg"):
        CandidateParams(friction_cone_deg=0.0)
    assert main(["--out", str(tmp_path / "bad"), "--scenes", "1", "--views", "3", "--shard-size", "4"]) == 2


def test_the_command_line_passes_the_proposal_count(box_dir: Path, tmp_path: Path) -> None:
    common = ["--scenes", "1", "--views", "2", "--shard-size", "2", "--split", "all", "--source", "dir",
              "--objects-dir", str(box_dir), "--workers", "1", "--max-minutes", "1e-9", "--no-progress"]
    assert main(["--out", str(tmp_path / "dense")] + common + ["--proposals", "32"]) == 0
    info = json.loads((tmp_path / "dense" / "manifest.json").read_text())
    assert info["params"]["candidates"]["proposals_per_object"] == 32
    assert main(["--out", str(tmp_path / "none")] + common + ["--proposals", "0"]) == 2
    assert main(["--out", str(tmp_path / "topped")] + common + ["--min-trials-per-object", "40"]) == 0
    info = json.loads((tmp_path / "topped" / "manifest.json").read_text())
    assert info["params"]["candidates"]["min_trials_per_object"] == 40
    assert main(["--out", str(tmp_path / "topped")] + common) == 2  # another top-up: not the same set


def test_sets_made_before_the_top_up_existed_resume(labelled: Path, box_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "old"
    out.mkdir()
    for name, data in _shard_bytes(labelled).items():
        (out / name).write_bytes(data)
    info = json.loads((labelled / "manifest.json").read_text())
    assert info["params"]["candidates"].pop("min_trials_per_object") == 0
    (out / "manifest.json").write_text(json.dumps(info))  # as a manifest written before the parameter
    again = generate(out, workers=1, **_settings(box_dir))
    assert (again.shards_written, again.shards_skipped) == (0, 2)
    topped = dict(_settings(box_dir), candidates=CandidateParams(antipodal_per_object=8, perturbed_per_object=4,
                                                                  random_per_object=6, min_trials_per_object=30))
    with pytest.raises(ValueError, match="candidates"):
        generate(out, workers=1, **topped)


def test_empty_labels_round_trip() -> None:
    empty = GraspLabels.empty()
    assert len(empty) == 0 and empty.successful_rectangles() == []
    arrays = {f"{k}_0000": v for k, v in empty.to_arrays().items()}
    assert len(GraspLabels.from_npz(arrays, 0)) == 0
