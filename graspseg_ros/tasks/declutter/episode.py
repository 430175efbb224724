"""The declutter loop: episodes of attempts over a world, an arm and a perception source (`io`), with the records.

Per episode: a new scene (``reset_scene``), the arm to its observation pose, then attempts until a stop rule
(`rules.EpisodeTracker`, `rules.perception_stop_reason`). Per attempt: home, then views in turn (`views`) until one
shows a grasp worth trying (`object_memory`, then `failures`), or, with view alignment, the aligner's view; the grasp is
executed and recorded (`records.AttemptRecord`, with the capture's images). The ground truth (`io.World.objects`) only
counts and names objects. After every episode the run folder is written (`report.write_run_folder`).
"""
from __future__ import annotations

import logging
import math
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from graspseg_ros.runtime.memory import release_free_memory
from graspseg_ros.tasks.declutter.config import DeclutterConfig
from graspseg_ros.tasks.declutter.failures import FailedGrasps
from graspseg_ros.tasks.declutter.figures import save_attempt_images
from graspseg_ros.tasks.declutter.io import (Arm, Capture, GoalLost, NodeFailure, NodeRestarted, Observation,
                                             PerceptionSource, TaskGrasp, ViewAligner, World, WorldLost, WorldObject)
from graspseg_ros.tasks.declutter.object_memory import (ObjectTracks, choose_object, closing_axis_angle, grasp_shape,
                                                        restricted, why_left)
from graspseg_ros.tasks.declutter.records import AttemptRecord, EpisodeRecord
from graspseg_ros.tasks.declutter.report import write_run_folder
from graspseg_ros.tasks.declutter.rules import (PLANNING_FAILURES, STOP_ERROR, STOP_NO_GRASP, STOP_NODE_FAILURE,
                                                STOP_TABLE_CLEAR, EpisodeTracker, ObjectCensus, census,
                                                footprint_width, perception_stop_reason)
from graspseg_ros.tasks.declutter.coverage import Footprint, camera_footprint
from graspseg_ros.tasks.declutter.views import (View, ViewSequence, extra_view_pose, object_view_poses, on_the_table,
                                                seen_from, view_name)
from graspseg_ros.visualization import draw_grasp


def object_under(labels: np.ndarray, u: float, v: float, objects: Sequence[WorldObject]) -> str:
    """Name of the object whose label is the most frequent in the 5 x 5 px window of ``labels`` at (u, v) ('':
    none)."""
    r, c = int(round(v)), int(round(u))
    if not (0 <= r < labels.shape[0] and 0 <= c < labels.shape[1]):
        return ""
    window = labels[max(r - 2, 0):r + 3, max(c - 2, 0):c + 3]
    values = window[window > 0]
    if values.size == 0:
        return ""
    label = int(np.bincount(values.astype(np.int64)).argmax())
    return next((o.name for o in objects if int(o.label) == label), "")


class DeclutterTask:
    """The episodes of a run (module docstring). ``aligner`` is needed with ``config.view_alignment``; ``log`` has
    info / warning / error (a logging.Logger, an rclpy logger); ``clock`` is the clock of the I/O's times."""

    def __init__(self, config: DeclutterConfig, world: World | None, arm: Arm, perception: PerceptionSource,
                 aligner: ViewAligner | None = None, *, run_dir: Path | str, log: Any = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if config.view_alignment and aligner is None:
            raise ValueError("view_alignment needs a view aligner")
        self.config, self.world, self.arm, self.perception, self.aligner = config, world, arm, perception, aligner
        self.scenario = config.build_scenario()
        self.limits, self.table, self.bin = config.limits(), config.table_region(), config.bin_region()
        self.extra_views = config.extra_views()
        self.run_dir = Path(run_dir)
        self.log = log if log is not None else logging.getLogger("declutter")
        self.clock = clock
        self.episodes: list[EpisodeRecord] = []
        self.attempts: list[AttemptRecord] = []
        self.failed = FailedGrasps(config.retry_exclusion_radius_m, config.collision_retry_radius_m)
        self.tracks = self.new_tracks()
        self._attempt_tracks: dict[int, Any] = {}  # instance id -> object track, of the last observation looked at
        self.home_camera: Any = None
        self.footprint: Footprint | None = None  # the table area a view shows (coverage views), None: unknown
        self.grasp_view: View | None = None  # where the last attempt's grasp was seen (in this episode)
        self.taken_off_hand: list[str] = []  # what the world took off the hand (in this episode)
        self.world_lost = False  # the last episode ended because the world restarted (io.WorldLost)
        self.passed_over = 0  # grasps the arm could not plan, passed over without an attempt (in this episode)

    def new_tracks(self) -> ObjectTracks:
        cfg = self.config
        return ObjectTracks(cfg.object_match_radius_m, cfg.object_moved_radius_m, cfg.give_up_after_failures)

    # ------------------------------------------------------------------------------------------------ run
    def write(self) -> dict:
        sc = self.scenario
        metrics = write_run_folder(self.run_dir, self.episodes, self.attempts,
                                   title=f"declutter {sc.name}: {sc.num_objects} objects, {sc.objects}")
        release_free_memory()  # the folder's files are built whole from every record: do not keep that peak
        return metrics

    def run(self) -> int:
        """Every episode, writing the run folder after each; 1 if an episode ended in a node failure."""
        code = 0
        for index in range(int(self.config.episodes)):
            record = self.run_episode(index)
            self.episodes.append(record)
            metrics = self.write()
            self.log.info(
                f"episode {index} done: {record.stop_reason}, {record.successes}/{record.attempts} grasps, "
                f"{record.objects_removed}/{record.objects_present} objects removed "
                f"({record.objects_left_graspable} graspable ones left), {record.wall_time_s:.0f} s")
            if record.objects_left:
                self.log.info("left on the table (footprint width, at world x, y: why): " + ", ".join(
                    f"{o['name']} {100 * o['footprint_width_m']:.1f} cm at ({o['x']:+.2f}, {o['y']:+.2f}) m: "
                    f"{o['why']}" for o in record.objects_left))
            if record.stop_reason == STOP_NODE_FAILURE:
                code = 1
                if not (self.world_lost and self.config.reset_scene and self.world is not None):
                    break  # a restarted world gets a new scene next episode; a node that is gone stays gone
        self.log.info(
            f"run done: GSR {100 * metrics['gsr']:.1f} % ({metrics['successes']}/{metrics['attempts']}), DR "
            f"{100 * metrics['dr']:.1f} % ({metrics['objects_removed']}/{metrics['objects_present']}); "
            f"results in {self.run_dir}")
        return code

    # ------------------------------------------------------------------------------------------------ ground truth
    def ground_truth(self, after_s: float | None) -> tuple[ObjectCensus, Sequence[WorldObject]] | None:
        """The census of the ground-truth objects (`io.World.objects`) and the objects; None without ground truth."""
        if self.world is None or not self.config.use_ground_truth:
            return None
        objects = self.world.objects(after_s)
        if objects is None:
            return None
        positions = np.array([o.position for o in objects], float)
        return census([o.label for o in objects], positions.reshape(-1, 3), self.table, self.bin), objects

    def objects_left(self, end: tuple[ObjectCensus, Sequence[WorldObject]]) -> list[dict[str, Any]]:
        """Name, horizontal footprint width (m), world x, y (m) and why (`object_memory.why_left`) of each object
        still on the table."""
        on_table = set(end[0].on_table)
        failed = self.tracks.failed()
        out = []
        for o in end[1]:
            if int(o.label) not in on_table:
                continue
            width = float(footprint_width(o.local_aabb_min, o.local_aabb_max, np.asarray(o.position, float),
                                          np.asarray(o.quaternion_xyzw, float)))
            out.append({"name": o.name or f"label {int(o.label)}", "x": float(o.position[0]),
                        "y": float(o.position[1]), "footprint_width_m": width,
                        "why": why_left(o.position, width, float(self.config.graspable_width_m), failed)})
        return out

    def object_name(self, capture: Capture, u: float, v: float) -> str:
        """Name of the ground-truth object under pixel (u, v) of ``capture`` ('' unknown)."""
        if self.world is None or not self.config.use_ground_truth:
            return ""
        labels = self.world.instance_labels(capture)
        objects = None if labels is None else self.world.objects(None)
        if labels is None or objects is None:
            return ""
        return object_under(np.asarray(labels), u, v, objects)

    # ------------------------------------------------------------------------------------------------ episode
    def run_episode(self, index: int) -> EpisodeRecord:
        sc, cfg = self.scenario, self.config
        seed = sc.seed + index
        started = self.clock()
        methods: dict[str, str] = {}
        scenario = {**sc.to_dict(), "seed": seed, "place_back": bool(cfg.place_back)}
        stop_reason, message, present = "", "", sc.num_objects
        tracker = EpisodeTracker(self.limits, sc.num_objects)
        self.failed = FailedGrasps(cfg.retry_exclusion_radius_m, cfg.collision_retry_radius_m)
        self.tracks, self._attempt_tracks = self.new_tracks(), {}
        self.grasp_view, self.taken_off_hand, self.passed_over = None, [], 0
        start = None
        try:
            if cfg.reset_scene and self.world is not None:
                self.world.reset_scene(sc, seed)
            self.arm.go_home()
            if cfg.view_alignment:  # a new scene: targets remembered from the last one mean nothing
                self.aligner.reset()  # type: ignore[union-attr]
            methods = self.perception.methods()
            self.home_camera = self.perception.current_camera_pose() if self.extra_views else None
            self.footprint = self.view_footprint()
            start = self.ground_truth(self.clock())
            if start is not None:
                present = len(start[0].on_table)
                tracker.num_objects = present
            self.log.info(f"episode {index}: {sc.num_objects} objects ({sc.scene_type}, {sc.objects}, "
                          f"seed {seed}), {present} on the table; methods {methods}")
            while not stop_reason:
                stop_reason = tracker.stop_reason(self.clock() - started) or self.attempt(index, tracker)
        except NodeFailure as exc:
            stop_reason, message = STOP_NODE_FAILURE, str(exc)
            self.world_lost = isinstance(exc, WorldLost)
            self.log.error(f"episode {index} ended: {exc}")
        except Exception as exc:
            stop_reason, message = STOP_ERROR, f"{type(exc).__name__}: {exc}"
            self.log.error(f"episode {index} ended by an error: {message}")
        # Objects carried into the bin (ground truth); without it, each successful grasp counts as one removal.
        removed = tracker.successes
        end = self.ground_truth(self.clock() if stop_reason != STOP_NODE_FAILURE else None)
        if start is not None and end is not None:
            removed = len(set(end[0].in_bin) - set(start[0].in_bin))
        if cfg.place_back:
            removed = 0
        left = self.objects_left(end) if end is not None else None
        limit = float(cfg.graspable_width_m)
        left_graspable = -1 if left is None else sum(o["footprint_width_m"] <= limit for o in left)
        return EpisodeRecord(episode=index, scenario=scenario, methods=methods, objects_present=present,
                             objects_removed=min(removed, present), attempts=tracker.attempts,
                             successes=tracker.successes, stop_reason=stop_reason,
                             wall_time_s=self.clock() - started, message=message,
                             objects_left_graspable=left_graspable, objects_left=left or [],
                             objects_given_up=[t.report() for t in self.tracks.given_up()],
                             objects_taken_off_hand=list(self.taken_off_hand),
                             grasps_passed_over=self.passed_over)

    def clear_hand(self, episode: int) -> bool:
        """After an object stayed on the fingers: the world takes it off the hand (`config.clear_stuck_hand`). False
        when it is not asked to or cannot (the episode then ends object_in_hand)."""
        if not self.config.clear_stuck_hand or self.world is None:
            return False
        taken = self.world.clear_hand()
        if taken is None:
            return False
        self.taken_off_hand.extend(taken)
        self.log.warning(f"episode {episode}: an object stayed on the open fingers; the world took "
                         f"{', '.join(taken) or 'nothing (the hand had let go)'} off the hand")
        return True

    def attempt(self, episode: int, tracker: EpisodeTracker) -> str:
        """One attempt; returns a stop reason found by perception ('' = go on). Records the attempt if one was
        made. NodeFailure propagates (after recording the attempt when it happened during execution), but for
        `io.NodeRestarted` (no attempt was made) and `io.GoalLost` (recorded as failed; the arm is back)."""
        number = tracker.attempts + 1
        t_start = self.clock()
        self.arm.go_home()
        before = self.ground_truth(t_start)
        requested = self.clock()
        try:
            observation, grasp, view, reason = self.observe(episode, number)
        except NodeRestarted as exc:  # the arm died while it planned a grasp (`io.Arm.plan_grasp`): nothing moved
            self.log.warning(f"episode {episode}: attempt {number} not made ({exc}); capturing again")
            return ""
        if reason or grasp is None or observation is None:
            return reason or STOP_NO_GRASP
        capture = observation.capture
        name = self.object_name(capture, grasp.rectangle.u, grasp.rectangle.v)
        record = AttemptRecord(
            episode=episode, attempt=number, instance_id=int(grasp.instance_id), object_name=name,
            grasp_quality=float(grasp.quality), grasp_width_m=float(grasp.width_m), success=False,
            failure_reason="", message="", os_score=math.nan, oe_score=math.nan, planning_time_s=math.nan,
            execution_time_s=math.nan, stage_times_s={}, wall_time_s=math.nan,
            objects_on_table_before=-1 if before is None else len(before[0].on_table), objects_on_table_after=-1,
            images={})
        failure: NodeFailure | None = None
        try:
            result = self.arm.execute_grasp(grasp, capture, bool(self.config.place_back))
            record.success, record.failure_reason, record.message = (bool(result.success), result.failure_reason,
                                                                     result.message)
            record.os_score, record.oe_score = float(result.os_score), float(result.oe_score)
            record.planning_time_s, record.execution_time_s = (float(result.planning_time_s),
                                                               float(result.execution_time_s))
        except NodeRestarted as exc:  # the arm never took the goal: no attempt was made, look again
            self.log.warning(f"episode {episode}: attempt {number} not made ({exc}); capturing again")
            return ""
        except NodeFailure as exc:  # the goal was sent: the attempt counts, once, as failed (exc.reason)
            failure = exc
            record.failure_reason, record.message = exc.reason, str(exc)
        done = self.clock()
        record.stage_times_s = self.stage_times(capture, requested, done)
        record.wall_time_s = done - t_start
        if failure is None or isinstance(failure, GoalLost):
            after = self.ground_truth(done)
            record.objects_on_table_after = -1 if after is None else len(after[0].on_table)
        record.images = self.save_images(episode, number, capture, grasp)
        tracker.record(record.success, record.failure_reason)
        if tracker.object_in_hand and self.clear_hand(episode):
            tracker.object_in_hand = False
        pose = self.perception.camera_pose(capture)
        self.failed.record(grasp, view, pose, record.success, record.failure_reason)
        track = self._attempt_tracks.get(int(grasp.instance_id))
        seen = next((o for o in observation.objects if o.instance_id == grasp.instance_id), None)
        shape = None if seen is None else grasp_shape(grasp, seen.centroid_m, pose)
        if self.tracks.record(track, number, record.success, record.failure_reason, closing_axis_angle(grasp, pose),
                              shape):
            self.log.warning(f"episode {episode}: setting aside object {track.key} at {np.round(track.position, 3)}"
                             f" after {track.failures} failures ({', '.join(track.reasons)}; attempts "
                             f"{track.attempts})")  # type: ignore[union-attr]
        self.attempts.append(record)
        outcome = "success" if record.success else f"failed ({record.failure_reason or 'unknown'})"
        self.log.info(
            f"episode {episode} attempt {number}: {name or 'instance ' + str(record.instance_id)}, quality "
            f"{record.grasp_quality:.2f}, width {100 * record.grasp_width_m:.1f} cm: {outcome}, "
            f"{record.wall_time_s:.1f} s")
        if failure is not None and not isinstance(failure, GoalLost):  # GoalLost: the arm is back, go on
            raise failure
        if self.config.view_alignment and record.failure_reason in PLANNING_FAILURES:
            # the aligner would hand the same target out again: tell it the arm cannot reach it
            self.aligner.avoid_last_target()  # type: ignore[union-attr]
        return ""

    def stage_times(self, capture: Capture, requested: float, done: float) -> dict[str, float]:
        """Wall seconds of each stage from the request to its result (`io.PerceptionSource.stage_ends`) and of the
        execution after the last."""
        times: dict[str, float] = {}
        previous = requested
        for name, at in self.perception.stage_ends(capture).items():
            times[name] = max(at - previous, 0.0)
            previous = at
        times["execution"] = max(done - previous, 0.0)
        return times

    def save_images(self, episode: int, attempt: int, capture: Capture, grasp: TaskGrasp | None,
                    prefix: str = "") -> dict[str, str]:
        """The capture's images and the chosen grasp over its overlay as PNGs (keys prefixed by ``prefix``)."""
        if not self.config.save_images:
            return {}
        try:
            images = dict(self.perception.images(capture))
            if grasp is not None:
                base = images.get("seg_overlay", images.get("grasp_overlay"))
                if base is not None and base.ndim == 3:
                    images["chosen_grasp"] = draw_grasp(base, grasp.rectangle)
            return save_attempt_images(self.run_dir, episode, attempt, {prefix + k: v for k, v in images.items()})
        except Exception as exc:  # images are a by-product: never lose the attempt over them
            self.log.warning(f"attempt images not saved: {type(exc).__name__}: {exc}")
            return {}

    # ------------------------------------------------------------------------------------------------ views
    def observe(self, episode: int,
                attempt: int) -> tuple[Observation | None, TaskGrasp | None, View | None, str]:
        """Look for a grasp from each view in turn (`views.ViewSequence`): (observation, grasp, view, '') for the
        first view with a grasp, else (None, None, None, stop reason): 'no_grasp' if any view showed an object,
        'table_clear' if none did. The images of a view that shows objects but no grasp are kept under the number
        ``attempt`` would have had (keys ``nograsp_view<i>_*``, i counting the views looked from)."""
        cfg = self.config
        seen_any = False
        allowed = not cfg.view_alignment and self.home_camera is not None
        views = ViewSequence(len(self.extra_views), cfg.object_views, cfg.object_view_spacing_m, self.table, allowed,
                             self.grasp_view if allowed and cfg.start_at_last_grasp_view else None,
                             cfg.coverage_views, self.footprint)
        for view in views:
            if view == 0 and views.index > 0:  # the attempt looked from another view first (the last grasp's)
                self.arm.go_home()
            elif not (self.move_camera_above(view) if isinstance(view, tuple) else view == 0 or self.go_to_view(view)):
                views.unreachable()
                continue
            if cfg.view_alignment:
                observation = self.aligner.align_and_observe()  # type: ignore[union-attr]
                # back to the observation pose: the pick's approach is planned from there, as without alignment;
                # the grasp stays valid, it is in the camera frame of the aligned capture
                self.arm.go_home()
            else:
                observation = self.perception.observe()
            observation, off_table = on_the_table(observation, self.perception.camera_pose(observation.capture),
                                                  self.table)
            if off_table:
                self.log.info(f"episode {episode}: {off_table} grasp(s) from {view_name(view)} lie outside the table "
                              "region; left out")
            grasp = observation.selected
            if grasp is not None and not cfg.view_alignment:  # the aligner keeps its own memory of failed targets
                grasp = self.plannable_grasp(episode, observation, grasp, view)
            objects = observation.objects
            with_grasps = sum(1 for o in objects if len(o.grasps))
            reason = perception_stop_reason(len(objects), with_grasps if grasp is not None else 0)
            seen_any |= len(objects) > 0
            if not reason:
                self.grasp_view = view
                return observation, grasp, view, ""
            if objects and observation.capture.stamp >= 0:
                self.save_images(episode, attempt, observation.capture, None, prefix=f"nograsp_view{views.index}_")
            self.log.info(f"episode {episode}: {len(objects)} object(s) seen from {view_name(view)}, "
                          f"{with_grasps} with grasps")
            views.showed_no_grasp(*seen_from(observation, self.perception.camera_pose(observation.capture)))
        reason = STOP_NO_GRASP if seen_any else STOP_TABLE_CLEAR
        self.log.info(f"episode {episode}: stopping ({reason})")
        return None, None, None, reason

    def plannable_grasp(self, episode: int, observation: Observation, selected: TaskGrasp,
                        view: View) -> TaskGrasp | None:
        """The grasp to try from ``observation`` (`grasp_to_try`) that the arm can plan (`io.Arm.plan_grasp`, with
        ``config.plan_before_execute``): one it cannot is remembered as the planning failure it would have been
        (`failures.FailedGrasps`, `object_memory.ObjectTracks`), without an attempt, and the next is asked for, at
        most ``config.max_plan_checks`` times. None: no grasp here worth sending."""
        cfg = self.config
        pose = self.perception.camera_pose(observation.capture)
        for _ in range(int(cfg.max_plan_checks)):
            grasp, switched = self.grasp_to_try(episode, observation, selected, view)
            if switched:
                self.log.info(f"episode {episode}: the selected grasp failed before; trying instance "
                              f"{grasp.instance_id} instead")  # type: ignore[union-attr]
            elif grasp is None:
                self.log.info(f"episode {episode}: the only grasps from {view_name(view)} are ones the arm found no "
                              "way to before")
            if grasp is None or not cfg.plan_before_execute:
                return grasp
            plan = self.arm.plan_grasp(grasp, observation.capture, bool(cfg.place_back))
            if plan.success:
                return grasp
            self.passed_over += 1
            self.log.info(f"episode {episode}: the arm cannot plan the grasp on instance {grasp.instance_id} "
                          f"({plan.failure_reason or 'unknown'}: {plan.message}); passing it over")
            reason = plan.failure_reason if plan.failure_reason in PLANNING_FAILURES else PLANNING_FAILURES[0]
            self.failed.record(grasp, view, pose, False, reason)
            self.tracks.record(self._attempt_tracks.get(int(grasp.instance_id)), 0, False, reason,
                               closing_axis_angle(grasp, pose))
        self.log.info(f"episode {episode}: {cfg.max_plan_checks} grasps from {view_name(view)} could not be "
                      "planned; looking elsewhere")
        return None

    def grasp_to_try(self, episode: int, observation: Observation, selected: TaskGrasp,
                     view: View) -> tuple[TaskGrasp | None, bool]:
        """The grasp to try from ``observation`` and whether it differs from the grasp-level choice: first the object
        (`object_memory.choose_object`: the fewest failures), then the grasp on it clear of failed ones
        (`failures.FailedGrasps.instead_of`); objects whose grasps are all ruled out give way to the next ones."""
        pose = self.perception.camera_pose(observation.capture)
        self._attempt_tracks = self.tracks.observe(observation, pose)
        skip: set[int] = set()
        while True:
            choice = choose_object(observation, self._attempt_tracks, selected, pose, skip, self.config.retry_shift_m)
            if choice.why:
                self.log.info(f"episode {episode}: {choice.why}")
            if choice.grasp is None:
                return None, False
            grasp, switched = self.failed.instead_of(choice.grasp, restricted(observation, choice.objects,
                                                                              choice.grasp), view, pose)
            if grasp is not None:
                return grasp, switched
            skip |= {o.instance_id for o in choice.objects}

    def view_footprint(self) -> Footprint | None:
        """The table area the observation pose's image shows (`coverage.camera_footprint` on the table region's
        floor); None without coverage views, the camera pose or the intrinsics."""
        if self.config.coverage_views <= 0 or self.home_camera is None:
            return None
        intrinsics = self.perception.camera_intrinsics()
        footprint = None if intrinsics is None else camera_footprint(self.home_camera, intrinsics, self.table.lower[2])
        if footprint is None:
            self.log.warning("the camera's footprint on the table is not known (no CameraInfo, or the camera does "
                             "not look down at it): no coverage views this episode")
        return footprint

    def go_to_view(self, view: int) -> bool:
        """Move the camera to extra view ``view`` (1-based). False (logged) when the observation camera pose is not
        known; a move that ends short still gives a view."""
        if self.home_camera is None:
            self.log.warning("extra view skipped: the observation pose's camera pose is not known yet")
            return False
        dx, dy = self.extra_views[view - 1]
        self.move_camera(*extra_view_pose(self.home_camera, (dx, dy)), f"extra view {view} ({dx:+.2f}, {dy:+.2f}) m")
        return True

    def move_camera_above(self, xy: tuple[float, float]) -> bool:
        """Move the camera straight above the world point ``xy`` (an object view), or as close as it gets of the
        pulled-back points; the view is used from wherever the arm stopped."""
        if self.home_camera is None:
            return False
        poses = object_view_poses(self.home_camera, xy, self.config.object_view_pullbacks_m)
        for k, ((position, quaternion), what) in enumerate(poses):
            if self.move_camera(position, quaternion, what, quiet=k + 1 < len(poses)):
                return True
        return True

    def move_camera(self, position: np.ndarray, quaternion: np.ndarray, what: str, quiet: bool = False) -> bool:
        reached, message = self.arm.move_camera(position, quaternion)
        if not reached and not quiet:
            self.log.warning(f"{what} not reached: {message}")
        return bool(reached)
