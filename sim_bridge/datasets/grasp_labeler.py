"""The grasp labeler of one worker process: builds a scene, renders its views, samples and tries grasp candidates
and turns the trials into per-view labels (image rectangles plus the 3D grasp in the camera frame).

Each candidate (sim_bridge.datasets.grasp_candidates) is tried with the floating Panda hand
(sim_bridge.floating_gripper: pre-grasp 10 cm back, approach, close, lift, shake), always from the same saved world
state. Every view stores the trials whose TCP projects inside the image; the arrays are those of
graspseg_ros.grasping.grasp_maps.GraspLabels (docs/grasp_labels.md).
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np

from graspseg_ros.camera_model import invert_pose
from graspseg_ros.grasping.grasp_maps import CANDIDATE_KINDS, GraspLabels
from graspseg_ros.grasping.rectangles import Grasp3D, grasp_to_rectangle, transform_grasp
from graspseg_ros.segmentation import data as sd
from sim_bridge.datasets import sharded
from sim_bridge.datasets.grasp_candidates import Candidate, object_candidates
from sim_bridge.datasets.grasp_params import GenerationParams
from sim_bridge.datasets.sharded import GenerationReport
from sim_bridge.datasets.tabletop import TabletopGenerator
from sim_bridge.floating_gripper import OUTCOMES

GRASP_FORMAT_VERSION = 1


@dataclass
class Trial:
    candidate: Candidate
    success: bool
    outcome: int


def trial_counts(trials: Sequence[Trial]) -> dict[str, Any]:
    """Trials and successes, in all, by candidate kind and by outcome."""
    by_kind = {k: [0, 0] for k in CANDIDATE_KINDS}
    by_outcome = {k: 0 for k in OUTCOMES}
    for t in trials:
        by_kind[CANDIDATE_KINDS[t.candidate.kind]][0] += 1
        by_kind[CANDIDATE_KINDS[t.candidate.kind]][1] += int(t.success)
        by_outcome[OUTCOMES[t.outcome]] += 1
    return {"trials": len(trials), "successes": int(sum(t.success for t in trials)),
            "by_kind": {k: {"trials": v[0], "successes": v[1]} for k, v in by_kind.items()},
            "by_outcome": by_outcome}


class GraspLabeler(TabletopGenerator):
    """Builds scenes, renders them, tries grasps and writes shards, in one pybullet DIRECT client (one per process)."""

    GENERATOR: ClassVar[str] = "sim_bridge.grasp_labels"  # the name manifests give this generator's sets
    PROGRESS_LABEL: ClassVar[str] = "grasps"
    SHARD_VERSIONS: ClassVar[Mapping[str, int]] = {"grasp_format_version": GRASP_FORMAT_VERSION}
    WRITES_COUNTS: ClassVar[bool] = True
    RECORDS_RUNS: ClassVar[bool] = True
    params: GenerationParams

    def __init__(self, params: GenerationParams) -> None:
        super().__init__(params)
        self.seconds = {"scene": 0.0, "render": 0.0, "candidates": 0.0, "trials": 0.0}

    # ------------------------------------------------------------------------------------------ manifest hooks
    @classmethod
    def manifest_fields(cls, params: Any, keys: Sequence[str]) -> dict[str, Any]:
        return {"grasp_format_version": GRASP_FORMAT_VERSION, "outcomes": list(OUTCOMES),
                "candidate_kinds": list(CANDIDATE_KINDS)}

    @classmethod
    def run_record(cls, workers: int, report: GenerationReport) -> dict[str, Any]:
        trials, seconds = int(report.counts.get("trials", 0)), report.seconds
        trial_seconds = float(report.worker_seconds.get("trials", 0.0))
        return dict(super().run_record(workers, report), trials=trials,
                    successes=int(report.counts.get("successes", 0)),
                    trials_per_hour=round(3600.0 * trials / seconds) if seconds > 0 else 0,
                    trial_seconds_per_trial=round(trial_seconds / trials, 4) if trials else None)

    @classmethod
    def progress_postfix(cls, counts: Mapping[str, Any]) -> dict[str, Any]:
        trials = int(counts.get("trials", 0))
        return {"trials": trials, "success": f"{int(counts.get('successes', 0)) / max(trials, 1):.2f}"}

    # ------------------------------------------------------------------------------------------------ a scene
    def build_scene(self, rng: np.random.Generator) -> tuple[Any, list[Any], dict[str, Any]]:
        """The default table and bin with random objects near the table centre; (static world, objects, meta)."""
        from sim_bridge.scene import TableConfig

        return self.place_objects(rng, self.params.randomization, TableConfig(), spawn_margin_m=0.1,
                                  spawn_reach_m=0.1)

    def render_views(self, rng: np.random.Generator, world: Any, objects: list[Any]) -> list[dict[str, Any]]:
        """``views_per_scene`` views, each {capture, instances, counts (pixels per label), semantic, camera}."""
        return [{"capture": v.capture, "instances": v.instances, "counts": v.counts, "semantic": v.semantic,
                 "camera": v.camera}
                for v in self.sample_views(rng, self.params.randomization, world, objects, self.min_pixels())]

    def min_pixels(self) -> int:
        """The visible pixels an object needs in some view to get candidates."""
        c = self.params.candidates
        return c.min_pixels if c.min_pixels > 0 else max(20, int(5e-4 * self.params.width * self.params.height))

    def candidates(self, rng: np.random.Generator, objects: list[Any], views: list[dict[str, Any]]
                   ) -> list[Candidate]:
        """The candidates of every object seen well enough, objects in random order, at most
        ``max_trials_per_scene`` in all."""
        cand = self.params.candidates
        min_pixels = self.min_pixels()
        seen = np.zeros(len(objects) + 1, dtype=np.int64)
        for view in views:
            seen = np.maximum(seen, view["counts"])
        order = rng.permutation(len(objects))
        out: list[Candidate] = []
        for k in order:
            obj = objects[int(k)]
            object_rng = np.random.default_rng([int(rng.integers(2 ** 62)), int(obj.label)])
            if seen[obj.label] < min_pixels or len(out) >= cand.max_trials_per_scene:
                continue
            found = object_candidates(self.client, obj.body_id, obj.label, object_rng, cand,
                                      self.params.gripper.max_opening)
            out.extend(found[:cand.max_trials_per_scene - len(out)])
        return out

    def run_trials(self, candidates: list[Candidate]) -> list[Trial]:
        from sim_bridge.floating_gripper import GraspTester

        tester = GraspTester(self.client, self.params.trial, self.params.gripper)
        try:
            trials = []
            for c in candidates:
                r = tester.test(c.position, c.quaternion, c.opening, c.body_id)
                trials.append(Trial(c, r.success, r.outcome_index))
            return trials
        finally:
            tester.close()

    def view_labels(self, trials: list[Trial], view: dict[str, Any]) -> GraspLabels:
        """The trials whose TCP projects inside the view, as its grasp labels."""
        cap = view["capture"]
        cam_pos, cam_quat = invert_pose(cap.position, cap.quaternion_xyzw)  # world expressed in the camera frame
        intr = self.intrinsics
        rows: dict[str, list[Any]] = {k: [] for k in ("rectangles", "labels", "success", "poses", "widths_m",
                                                       "outcomes", "kinds", "visible", "trial_ids")}
        instances = view["instances"]
        for t_id, trial in enumerate(trials):
            c = trial.candidate
            g = transform_grasp(Grasp3D(c.position, c.quaternion, c.opening), cam_pos, cam_quat)
            if g.position[2] <= 1e-3:
                continue
            try:
                rect = grasp_to_rectangle(g, intr, self.params.jaw_size_m)
            except ValueError:
                continue
            if not (-0.5 <= rect.u < intr.width - 0.5 and -0.5 <= rect.v < intr.height - 0.5):
                continue
            rows["rectangles"].append(rect.as_array())
            rows["labels"].append(c.label)
            rows["success"].append(trial.success)
            rows["poses"].append(g.as_array())
            rows["widths_m"].append(c.opening)
            rows["outcomes"].append(trial.outcome)
            rows["kinds"].append(c.kind)
            rows["visible"].append(int(instances[int(round(rect.v)), int(round(rect.u))]) == c.label)
            rows["trial_ids"].append(t_id)
        if not rows["labels"]:
            return GraspLabels.empty()
        return GraspLabels(
            rectangles=np.asarray(rows["rectangles"], np.float32).reshape(-1, 5),
            labels=np.asarray(rows["labels"], np.int32), success=np.asarray(rows["success"], bool),
            poses=np.asarray(rows["poses"], np.float32).reshape(-1, 7),
            widths_m=np.asarray(rows["widths_m"], np.float32), outcomes=np.asarray(rows["outcomes"], np.uint8),
            kinds=np.asarray(rows["kinds"], np.uint8), visible=np.asarray(rows["visible"], bool),
            trial_ids=np.asarray(rows["trial_ids"], np.int32))

    def label_scene(self, scene_index: int) -> tuple[list[dict[str, np.ndarray]], dict[str, Any]]:
        """All views of one scene as per-view shard arrays (names without the view suffix), and the scene's counts."""
        import pybullet as p

        params = self.params
        rng = params.scene_rng(scene_index)
        t0 = time.perf_counter()
        world, objects, meta = self.build_scene(rng)
        t1 = time.perf_counter()
        views = self.render_views(rng, world, objects)
        t2 = time.perf_counter()
        candidates = self.candidates(rng, objects, views)
        t3 = time.perf_counter()
        trials = self.run_trials(candidates)
        t4 = time.perf_counter()
        for key, dt in (("scene", t1 - t0), ("render", t2 - t1), ("candidates", t3 - t2), ("trials", t4 - t3)):
            self.seconds[key] += dt
        keys = np.array([o.spec.key for o in objects], dtype=str)
        poses = np.array([np.concatenate(p.getBasePositionAndOrientation(o.body_id, physicsClientId=self.client))
                          for o in objects], dtype=np.float64).reshape(-1, 7)
        out = []
        for view in views:
            cap = view["capture"]
            labels = self.view_labels(trials, view)
            view_meta = dict(meta, camera=view["camera"],
                             visible_objects=int(np.count_nonzero(view["counts"][1:] >= 1)),
                             scene_trials=len(trials), view_trials=len(labels),
                             view_successes=int(labels.success.sum()))
            arrays: dict[str, np.ndarray] = {
                "depth": sd.encode_depth(cap.depth),
                "instances": view["instances"].astype(np.uint8),
                "semantic": view["semantic"],
                "object_keys": keys,
                "object_poses": poses,
                "camera_pose": np.concatenate([np.asarray(cap.position, float),
                                               np.asarray(cap.quaternion_xyzw, float)]),
                "meta": np.array(json.dumps(sharded.rounded(view_meta), sort_keys=True)),
            }
            if params.save_rgb:
                arrays["rgb"] = cap.rgb
            arrays.update(labels.to_arrays())
            out.append(arrays)
        counts = trial_counts(trials)
        counts["scenes"] = 1
        counts["objects"] = len(objects)
        counts["view_labels"] = int(sum(len(v["grasp_labels"]) for v in out))
        counts["view_successes"] = int(sum(int(v["grasp_success"].sum()) for v in out))
        return out, counts

    def scene_views(self, scene_index: int) -> tuple[list[dict[str, np.ndarray]], dict[str, Any]]:
        return self.label_scene(scene_index)
