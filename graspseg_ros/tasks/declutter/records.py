"""Records of a declutter run (one `AttemptRecord` per pick, one `EpisodeRecord` per episode) and their metrics.

`episode_metrics` gives GSR (grasp success rate: successful attempts / attempts; a pick is successful when the arm
reports ``success``: the object was lifted and held until the end of the carry), DR (declutter rate: objects carried
off the table by successful grasps / objects on the table at the start, pooled over the episodes; objects that fall
or are knocked off are *not* removed) and OS / OE (the three-stage grasping paper's overlap and orientation-error
scores, eqs. 1 and 2, 0..1; NaN for "not measured", `score_or_nan`). Times are wall-clock seconds as seen by the
task; `json_safe` writes NaN as ``null``. docs/declutter.md defines the metrics.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Iterable, Mapping, Sequence, TypeVar

import numpy as np

from graspseg_ros.tasks.declutter.rules import PLANNING_FAILURES

STOP_REASONS = ("table_clear", "no_grasp", "consecutive_failures", "max_attempts", "node_failure", "timeout",
                "error", "object_in_hand")
ARM_FAILURE_REASONS = ("no_ik", "unreachable", "collision_on_approach", "empty_grasp", "slip_while_carrying",
                       "timeout", "invalid_goal", "stuck_in_hand")
# stages in pipeline order; stages not listed here follow in order of first appearance
STAGE_ORDER = ("capture", "segmentation", "detection", "matching", "execution")
UNKNOWN_REASON = "unknown"

_NAN = float("nan")


def score_or_nan(value: float | None) -> float:
    """An OS / OE score from the ExecuteGrasp result: NaN for "not measured" (negative, None or non-finite)."""
    if value is None:
        return _NAN
    value = float(value)
    return value if math.isfinite(value) and value >= 0.0 else _NAN


def float_or_nan(value: Any) -> float:
    return _NAN if value is None else float(value)


def json_safe(value: Any) -> Any:
    """``value`` with NaN / inf floats as None and numpy scalars / arrays as plain Python (for strict JSON)."""
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


def _check_keys(cls: type, data: Mapping[str, Any]) -> None:
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"{cls.__name__}.from_dict: unknown keys {unknown}; known keys are {sorted(known)}")


def _finite(values: Iterable[float]) -> np.ndarray:
    arr = np.asarray([float(v) for v in values if v is not None], dtype=float)
    return arr[np.isfinite(arr)]


def _mean(values: Iterable[float]) -> float:
    arr = _finite(values)
    return float(arr.mean()) if arr.size else _NAN


def _median(values: Iterable[float]) -> float:
    arr = _finite(values)
    return float(np.median(arr)) if arr.size else _NAN


def _percentile(values: Iterable[float], q: float) -> float:
    arr = _finite(values)
    return float(np.percentile(arr, q)) if arr.size else _NAN


def _ratio(num: float, den: float) -> float:
    return float(num) / float(den) if den > 0 else _NAN


def _sorted_counts(items: Iterable[str]) -> dict[str, int]:
    """Counts of the items, most frequent first (ties by name)."""
    counts = Counter(items)
    return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


_R = TypeVar("_R", bound="_Record")


class _Record:
    """JSON round trip of the record dataclasses below."""

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-safe dict (NaN as None)."""
        return json_safe(asdict(self))  # type: ignore[call-overload]

    @classmethod
    def from_dict(cls: type[_R], data: Mapping[str, Any]) -> _R:
        """Inverse of :meth:`to_dict` (None floats back to NaN through the record's checks); ValueError on unknown
        keys."""
        _check_keys(cls, data)
        return cls(**dict(data))


@dataclass
class AttemptRecord(_Record):
    """One pick attempt of a declutter episode.

    ``attempt`` is 1-based within the episode. ``failure_reason`` is '' on success, otherwise an arm reason
    (:data:`ARM_FAILURE_REASONS`) or a task-node reason ('no_result', 'node_died', ...). ``os_score`` /
    ``oe_score`` are NaN when not measured (convert the action's -1 with :func:`score_or_nan`).
    ``grasp_width_m`` is the commanded pad opening (m). ``stage_times_s`` maps a stage ('capture', 'segmentation',
    'detection', 'matching', 'execution', ...) to wall seconds; ``wall_time_s`` is the whole attempt.
    ``objects_on_table_*`` are -1 when unknown. ``images`` maps an image key to its path relative to the run
    folder (see :func:`save_attempt_images`); the contact sheet shows them in this dict's order.
    """

    episode: int
    attempt: int
    instance_id: int = -1
    object_name: str = ""
    grasp_quality: float = _NAN
    grasp_width_m: float = _NAN
    success: bool = False
    failure_reason: str = ""
    message: str = ""
    os_score: float = _NAN
    oe_score: float = _NAN
    planning_time_s: float = _NAN
    execution_time_s: float = _NAN
    stage_times_s: dict[str, float] = field(default_factory=dict)
    wall_time_s: float = _NAN
    objects_on_table_before: int = -1
    objects_on_table_after: int = -1
    images: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.episode = int(self.episode)
        self.attempt = int(self.attempt)
        if self.episode < 0:
            raise ValueError(f"AttemptRecord.episode must be >= 0, got {self.episode}")
        if self.attempt < 1:
            raise ValueError(f"AttemptRecord.attempt is 1-based, got {self.attempt}")
        self.instance_id = int(self.instance_id)
        self.object_name = str(self.object_name)
        self.success = bool(self.success)
        self.failure_reason = str(self.failure_reason)
        if self.success and self.failure_reason:
            raise ValueError(f"a successful attempt has failure_reason '', got {self.failure_reason!r} "
                             f"(episode {self.episode}, attempt {self.attempt})")
        self.message = str(self.message)
        for name in ("grasp_quality", "grasp_width_m", "planning_time_s", "execution_time_s", "wall_time_s"):
            setattr(self, name, float_or_nan(getattr(self, name)))
        self.os_score = score_or_nan(self.os_score)
        self.oe_score = score_or_nan(self.oe_score)
        self.stage_times_s = {str(k): float_or_nan(v) for k, v in dict(self.stage_times_s).items()}
        self.objects_on_table_before = int(self.objects_on_table_before)
        self.objects_on_table_after = int(self.objects_on_table_after)
        self.images = {str(k): str(v) for k, v in dict(self.images).items()}

    @property
    def outcome(self) -> str:
        """'success', or the failure reason ('unknown' when a failure has no reason)."""
        return "success" if self.success else (self.failure_reason or UNKNOWN_REASON)


LEFT_OBJECT_FIELDS = ("footprint_width_m", "x", "y")  # the numbers of each entry of EpisodeRecord.objects_left


@dataclass
class EpisodeRecord(_Record):
    """One declutter episode.

    ``scenario`` describes the scene (name, scene_type, num_objects, seed, split, robot, objects_dir, ...);
    ``methods`` names the methods used (e.g. {'segmentation': ..., 'grasping': ...}). ``objects_present`` = objects
    on the table at the start; ``objects_removed`` = objects carried off by successful grasps (objects that fell or
    were knocked off are not counted). ``stop_reason`` is one of :data:`STOP_REASONS`.
    """

    episode: int
    scenario: dict[str, Any] = field(default_factory=dict)
    methods: dict[str, str] = field(default_factory=dict)
    objects_present: int = 0
    objects_removed: int = 0
    attempts: int = 0
    successes: int = 0
    stop_reason: str = "error"
    wall_time_s: float = _NAN
    message: str = ""
    objects_left_graspable: int = -1  # objects still on the table at the end that a top-down grasp could hold
    #   (ground truth: a horizontal footprint width within the hand's opening); -1 = not known
    objects_left: list[dict[str, Any]] = field(default_factory=list)  # each object still on the table at the end
    #   (ground truth): {"name", "footprint_width_m" (horizontal, m), "x", "y" (world, m), "why"}; empty when not
    #   known
    objects_given_up: list[dict[str, Any]] = field(default_factory=list)  # each object the task set aside after
    #   failing on it (object_memory.TrackedObject.report): {"object", "x", "y", "z" (world, m; camera frame where
    #   the camera pose is unknown), "attempts" (numbers), "failure_reasons"}
    objects_taken_off_hand: list[str] = field(default_factory=list)  # objects that stayed on the open fingers and
    #   that the world took off the hand (`config.clear_stuck_hand`); they count as not removed
    grasps_passed_over: int = 0  # grasps the arm could not plan (`config.plan_before_execute`), passed over before
    #   anything moved: not attempts

    def __post_init__(self) -> None:
        self.episode = int(self.episode)
        self.objects_left_graspable = int(self.objects_left_graspable)
        self.objects_left = [{"name": str(o["name"]), **{k: float_or_nan(o[k]) for k in LEFT_OBJECT_FIELDS},
                              "why": str(o.get("why", ""))} for o in self.objects_left]
        self.objects_given_up = [dict(o) for o in self.objects_given_up]
        self.scenario = dict(self.scenario)
        self.methods = {str(k): str(v) for k, v in dict(self.methods).items()}
        for name in ("objects_present", "objects_removed", "attempts", "successes", "grasps_passed_over"):
            value = int(getattr(self, name))
            if value < 0:
                raise ValueError(f"EpisodeRecord.{name} must be >= 0, got {value} (episode {self.episode})")
            setattr(self, name, value)
        if self.objects_removed > self.objects_present:
            raise ValueError(f"EpisodeRecord: objects_removed {self.objects_removed} > objects_present "
                             f"{self.objects_present} (episode {self.episode})")
        if self.stop_reason not in STOP_REASONS:
            raise ValueError(f"EpisodeRecord.stop_reason must be one of {STOP_REASONS}, got {self.stop_reason!r}")
        self.wall_time_s = float_or_nan(self.wall_time_s)
        self.message = str(self.message)

    @property
    def declutter_rate(self) -> float:
        """objects_removed / objects_present of this episode (NaN with no objects)."""
        return _ratio(self.objects_removed, self.objects_present)


def stage_names(attempts: Sequence[AttemptRecord]) -> list[str]:
    """Stage keys used by the attempts: those of :data:`STAGE_ORDER` first (in that order), then the others in
    order of first appearance."""
    seen: list[str] = []
    for att in attempts:
        for name in att.stage_times_s:
            if name not in seen:
                seen.append(name)
    known = [s for s in STAGE_ORDER if s in seen]
    return known + [s for s in seen if s not in STAGE_ORDER]


def episode_metrics(episodes: Sequence[EpisodeRecord], attempts: Sequence[AttemptRecord]) -> dict[str, Any]:
    """Benchmark metrics of any number of episodes and their attempt records.

    Attempt and success counts come from the attempt records (the episodes' own counters are not used); object
    counts and stop reasons from the episode records. Keys:

    * ``episodes``, ``attempts``, ``successes`` (int)
    * ``gsr`` = successes / attempts (NaN without attempts)
    * ``planning_failures``: attempts the arm found no way to (``PLANNING_FAILURES``: the hand never moved to the
      object); ``gsr_executed`` = successes / (attempts - planning_failures), the rate over grasps the arm carried
      out, as robot papers count them; ``grasps_passed_over``: grasps the arm could not plan, passed over before
      anything moved (not attempts, `EpisodeRecord.grasps_passed_over`)
    * ``objects_present``, ``objects_removed`` (int, summed over the episodes); ``dr`` = removed / present pooled
      (NaN when nothing was present); ``dr_mean_per_episode`` = mean of the per-episode rates (episodes with
      objects only)
    * ``os_mean``, ``oe_mean`` over the attempts where the score was measured (NaN if none); ``os_count``,
      ``oe_count`` the number of such attempts
    * ``planning_time_s``, ``execution_time_s``: {'mean', 'median'}; ``wall_time_per_attempt_s``: {'mean',
      'median', 'p90'}; ``episode_wall_time_s``: {'mean', 'total'} (s; NaN values ignored)
    * ``stage_time_s``: {stage: mean s over the attempts that report the stage}
    * ``failure_reasons``: {reason: count} over the failed attempts, most frequent first ('unknown' for a failure
      without a reason); ``stop_reasons``: {stop reason: episodes}, most frequent first
    """
    n_att = len(attempts)
    successes = sum(1 for a in attempts if a.success)
    unplanned = sum(1 for a in attempts if not a.success and a.failure_reason in PLANNING_FAILURES)
    present = sum(e.objects_present for e in episodes)
    removed = sum(e.objects_removed for e in episodes)
    os_values = _finite(a.os_score for a in attempts if a.os_score >= 0)
    oe_values = _finite(a.oe_score for a in attempts if a.oe_score >= 0)
    walls = [a.wall_time_s for a in attempts]
    plans = [a.planning_time_s for a in attempts]
    execs = [a.execution_time_s for a in attempts]
    ep_walls = _finite(e.wall_time_s for e in episodes)
    return {
        "episodes": len(episodes),
        "attempts": n_att,
        "successes": successes,
        "gsr": _ratio(successes, n_att),
        "planning_failures": unplanned,
        "gsr_executed": _ratio(successes, n_att - unplanned),
        "objects_present": present,
        "objects_removed": removed,
        "dr": _ratio(removed, present),
        "dr_mean_per_episode": _mean(e.declutter_rate for e in episodes if e.objects_present > 0),
        # DR among the objects a top-down parallel-jaw grasp could hold at all: removed / (removed + graspable
        # ones left), over the episodes that know what was left (NaN when none does)
        "dr_graspable": _ratio(sum(e.objects_removed for e in episodes if e.objects_left_graspable >= 0),
                               sum(e.objects_removed + e.objects_left_graspable for e in episodes
                                   if e.objects_left_graspable >= 0)),
        "objects_taken_off_hand": sum(len(e.objects_taken_off_hand) for e in episodes),
        "grasps_passed_over": sum(e.grasps_passed_over for e in episodes),
        "os_mean": float(os_values.mean()) if os_values.size else _NAN,
        "os_count": int(os_values.size),
        "oe_mean": float(oe_values.mean()) if oe_values.size else _NAN,
        "oe_count": int(oe_values.size),
        "planning_time_s": {"mean": _mean(plans), "median": _median(plans)},
        "execution_time_s": {"mean": _mean(execs), "median": _median(execs)},
        "wall_time_per_attempt_s": {"mean": _mean(walls), "median": _median(walls), "p90": _percentile(walls, 90)},
        "episode_wall_time_s": {"mean": float(ep_walls.mean()) if ep_walls.size else _NAN,
                                "total": float(ep_walls.sum()) if ep_walls.size else _NAN},
        "stage_time_s": {s: _mean(a.stage_times_s[s] for a in attempts if s in a.stage_times_s)
                         for s in stage_names(attempts)},
        "failure_reasons": _sorted_counts(a.outcome for a in attempts if not a.success),
        "stop_reasons": _sorted_counts(e.stop_reason for e in episodes),
    }
