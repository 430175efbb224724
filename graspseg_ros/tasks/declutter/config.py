"""`DeclutterConfig`: the declutter task's settings (scenario, views, stop and retry rules, regions, run folder)."""
from __future__ import annotations

import math
from dataclasses import dataclass

from graspseg_ros.settings import setting
from graspseg_ros.tasks.declutter.rules import (DEFAULT_BIN_REGION, DEFAULT_TABLE_REGION, GRASPABLE_WIDTH, SCENARIOS,
                                                 SCENE_TYPES, SOURCES, SPLITS, ROBOTS, EpisodeLimits, Scenario,
                                                 WorldBox, scenario_from)


@dataclass(frozen=True)
class DeclutterConfig:
    scenario: str = setting("mid", "named scene (graspseg_ros.tasks.declutter.rules.SCENARIOS)",
                            choices=tuple(SCENARIOS))
    scene_type: str = setting("", f"layout ({', '.join(SCENE_TYPES)}); '' = the scenario's")
    num_objects: int = setting(0, "0 = the scenario's")
    split: str = setting("", f"object split ({', '.join(SPLITS)}); '' = the scenario's (test)")
    object_source: str = setting("", f"object set ({', '.join(SOURCES)}); '' = the scenario's (mixed)")
    objects_dir: str = setting("", "folder of object URDFs with object_source dir")
    robot: str = setting("panda", "recorded with the results (the sim's and the arm's own robot decide)",
                         choices=ROBOTS)
    seed: int = setting(0, "episode i uses seed + i")
    max_rest_width_m: float = setting(0.0, "> 0: only objects whose narrower side lying flat is at most this wide "
                                           "(what a top-down grasp can hold); 0 = every object of the split")
    episodes: int = setting(1, "episodes of the run")
    reset_scene: bool = setting(True, "a new scene (/sim/reset_scene) before each episode (sim only)")
    view_alignment: bool = setting(False, "each attempt asks the view alignment (monozone_view_alignment) to move the "
                                          "camera and detect, instead of the fixed and object views")
    extra_views_m: tuple[float, ...] = setting(
        (0.15, 0.0, -0.15, 0.0, 0.0, 0.2, 0.0, -0.2),
        "(dx, dy) pairs: world offsets of the camera from its observation pose, looked from in turn when that view "
        "shows nothing to grasp; [] = the observation pose only (and no object views)")
    start_at_last_grasp_view: bool = setting(True, "an attempt looks first from the view that showed the last "
                                                   "attempt's grasp, then from the others in turn")
    object_views: int = setting(4, "then up to this many views from straight above objects that showed no grasp")
    coverage_views: int = setting(8, "then up to this many views above the parts of the table no view showed yet "
                                     "(from the camera's footprint, CameraInfo); 0 = none")
    object_view_pullbacks_m: tuple[float, ...] = setting(
        (0.05, 0.1, 0.15), "an object view the arm cannot reach is tried this much nearer the robot's base, in turn")
    object_view_spacing_m: float = setting(0.08, "an object this close to where the camera already looked gets no "
                                                 "view of its own")
    place_back: bool = setting(False, "put each object back after the lift (OS / OE mode)")
    clear_stuck_hand: bool = setting(True, "an object that stays on the open fingers after every release is taken "
                                           "off the hand by the world (the sim; a person would) and the episode "
                                           "goes on; without it, or in a world that cannot, the episode ends "
                                           "object_in_hand")
    max_consecutive_failures: int = setting(3, "failed attempts in a row that end an episode (Fast UOIS: 3, VGN: 2)")
    planning_failures_end_episode: bool = setting(False, "no_ik / unreachable count towards "
                                                         "max_consecutive_failures (they always count as attempts)")
    plan_before_execute: bool = setting(True, "the arm plans each grasp before it is sent (nothing moves); one it "
                                              "cannot plan is passed over, not attempted, and the view's next grasp "
                                              "is tried (fixed views; the view aligner keeps its own targets)")
    max_plan_checks: int = setting(6, "grasps of one view passed over as unplannable before the view counts as "
                                      "showing none")
    retry_exclusion_radius_m: float = setting(0.03, "a grasp this close (world) to one that failed in the episode "
                                                    "is not tried again")
    collision_retry_radius_m: float = setting(0.1, "a grasp that met something on the way down may be tried again "
                                                   "after a success this close to it; 0 = never, .inf = any success")
    retry_shift_m: float = setting(0.015, "a retry on an object that failed must change what failed: turn the "
                                          "closing axis 30 deg, the approach 15 deg (another view) or move the "
                                          "grasp this far on the object; an object with no such grasp waits for "
                                          "another view; 0 = the same grasp may be tried again")
    give_up_after_failures: int = setting(3, "an object that failed this many times (planning failures left "
                                             "out) is set aside and reported as given up; 0 = never")
    object_match_radius_m: float = setting(0.04, "an object seen this close (world) to one seen before is the same "
                                                 "object (failures are counted per object)")
    object_moved_radius_m: float = setting(0.15, "the object of the last failure, if nothing is that close, is the "
                                                 "nearest new object within this (it rolled)")
    max_attempts: int = setting(0, "0 = 2 x objects + 5")
    max_episode_time_s: float = setting(1800.0, "wall time of one episode")
    use_ground_truth: bool = setting(True, "sim only: count objects on the table / in the bin, name the grasped "
                                           "object (evaluation, never used to decide)")
    graspable_width_m: float = setting(GRASPABLE_WIDTH, "objects left with a narrower footprint count as graspable")
    table_region_lower_m: tuple[float, ...] = setting(DEFAULT_TABLE_REGION.lower, "world box of 'on the table'")
    table_region_upper_m: tuple[float, ...] = setting(DEFAULT_TABLE_REGION.upper, "world box of 'on the table'")
    bin_region_lower_m: tuple[float, ...] = setting(DEFAULT_BIN_REGION.lower, "world box of 'in the bin'")
    bin_region_upper_m: tuple[float, ...] = setting(DEFAULT_BIN_REGION.upper, "world box of 'in the bin'")
    output_dir: str = setting("runs", "parent folder of the run folder")
    run_name: str = setting("", "run folder name; '' = declutter-<UTC time>")
    save_images: bool = setting(True, "per-attempt images and the contact sheet")

    def __post_init__(self) -> None:
        if int(self.episodes) < 1:
            raise ValueError(f"episodes must be >= 1, got {self.episodes}")
        if int(self.object_views) < 0 or int(self.coverage_views) < 0:
            raise ValueError(f"object_views and coverage_views must be >= 0, got {self.object_views}, "
                             f"{self.coverage_views}")
        if not (math.isfinite(float(self.retry_shift_m)) and float(self.retry_shift_m) >= 0):
            raise ValueError(f"retry_shift_m must be a finite value >= 0 m, got {self.retry_shift_m}")
        if int(self.max_plan_checks) < 1:
            raise ValueError(f"max_plan_checks must be >= 1, got {self.max_plan_checks}")
        if len(self.extra_views_m) % 2:
            raise ValueError(f"extra_views_m must hold (dx, dy) pairs, got {len(self.extra_views_m)} values")
        self.build_scenario()
        self.limits()
        self.table_region()
        self.bin_region()

    def build_scenario(self) -> Scenario:
        return scenario_from(self.scenario, scene_type=self.scene_type or None, num_objects=self.num_objects or None,
                             split=self.split or None, object_source=self.object_source or None,
                             objects_dir=self.objects_dir or None, robot=self.robot, seed=int(self.seed),
                             max_rest_width=float(self.max_rest_width_m))

    def limits(self) -> EpisodeLimits:
        return EpisodeLimits(int(self.max_consecutive_failures), int(self.max_attempts),
                             float(self.max_episode_time_s), bool(self.planning_failures_end_episode))

    def extra_views(self) -> list[tuple[float, float]]:
        """The (dx, dy) offsets (m) of the extra views."""
        v = [float(x) for x in self.extra_views_m]
        return [(v[i], v[i + 1]) for i in range(0, len(v), 2)]

    def table_region(self) -> WorldBox:
        return WorldBox(tuple(self.table_region_lower_m), tuple(self.table_region_upper_m))

    def bin_region(self) -> WorldBox:
        return WorldBox(tuple(self.bin_region_lower_m), tuple(self.bin_region_upper_m))
