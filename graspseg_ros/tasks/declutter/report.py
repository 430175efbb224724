"""Records, metrics and report files of the declutter benchmark (ROS-free: numpy, opencv, matplotlib, stdlib).

A declutter *episode* puts a scene of objects on the table and lets the task node pick objects one at a time until
the table is clear or it gives up. Every pick is an *attempt*. The task node fills one :class:`AttemptRecord` per
attempt and one :class:`EpisodeRecord` per episode; :func:`write_run_folder` turns a run (any number of episodes)
into summary.json, attempts.csv, summary.md, plots and a contact sheet of the per-attempt images, and
:func:`write_benchmark_report` tabulates several runs side by side.

Metrics (:func:`episode_metrics`):

* **GSR, grasp success rate** = successful attempts / attempts, over every attempt of the episodes (a pick counts
  as successful when the arm reports ``success``: the object was lifted and held until the end of the carry).
  NaN when there were no attempts.
* **DR, declutter rate** = objects carried off the table by successful grasps / objects on the table at the start
  of the episode, pooled over the episodes (sum of removed / sum of present). Objects that fall or are knocked off
  the table are *not* removed: the caller supplies ``EpisodeRecord.objects_removed`` counted that way.
  ``dr_mean_per_episode`` is the unweighted mean of the per-episode rates. NaN when no object was present.
* **OS / OE** (overlap and orientation-error scores of the three-stage grasping paper, eqs. 1 and 2; unitless,
  0..1): means over the attempts where they were measured. The ExecuteGrasp action returns -1 for "not measured";
  records keep NaN for that (:func:`score_or_nan`), and negative values in a record are ignored as well.

Times are wall-clock seconds as seen by the task node. JSON files hold NaN as ``null``.
"""
from __future__ import annotations

import csv
import json
import math
import re
import warnings
from collections import Counter
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence, TypeVar

import cv2
import numpy as np

from graspseg_ros.tasks.declutter.rules import PLANNING_FAILURES
from graspseg_ros.grasping.rectangles import GraspRectangle

STOP_REASONS = ("table_clear", "no_grasp", "consecutive_failures", "max_attempts", "node_failure", "timeout",
                "error", "object_in_hand")
ARM_FAILURE_REASONS = ("no_ik", "unreachable", "collision_on_approach", "empty_grasp", "slip_while_carrying",
                       "timeout", "invalid_goal", "stuck_in_hand")
# stages in pipeline order; stages not listed here follow in order of first appearance
STAGE_ORDER = ("capture", "segmentation", "detection", "matching", "execution")
UNKNOWN_REASON = "unknown"

SUMMARY_JSON = "summary.json"
ATTEMPTS_CSV = "attempts.csv"
SUMMARY_MD = "summary.md"
SUCCESS_PLOT = "success_per_attempt.png"
STAGE_PLOT = "stage_times.png"
CONTACT_SHEET = "contact_sheet.png"
ATTEMPT_IMAGE_DIR = "attempts"

_NAN = float("nan")
_KEY_PATTERN = re.compile(r"^[A-Za-z0-9_\-]+$")


# ================================================================================================ helpers
def score_or_nan(value: float | None) -> float:
    """An OS / OE score from the ExecuteGrasp result: NaN for "not measured" (negative, None or non-finite)."""
    if value is None:
        return _NAN
    value = float(value)
    return value if math.isfinite(value) and value >= 0.0 else _NAN


def _float_or_nan(value: Any) -> float:
    return _NAN if value is None else float(value)


def _json_safe(value: Any) -> Any:
    """``value`` with NaN / inf floats as None and numpy scalars / arrays as plain Python (for strict JSON)."""
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_safe(value.tolist())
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


# ================================================================================================ records
_R = TypeVar("_R", bound="_Record")


class _Record:
    """JSON round trip of the record dataclasses below."""

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-safe dict (NaN as None)."""
        return _json_safe(asdict(self))  # type: ignore[call-overload]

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
            setattr(self, name, _float_or_nan(getattr(self, name)))
        self.os_score = score_or_nan(self.os_score)
        self.oe_score = score_or_nan(self.oe_score)
        self.stage_times_s = {str(k): _float_or_nan(v) for k, v in dict(self.stage_times_s).items()}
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
    #   (ground truth): {"name", "footprint_width_m" (horizontal, m), "x", "y" (world, m)}; empty when not known

    def __post_init__(self) -> None:
        self.episode = int(self.episode)
        self.objects_left_graspable = int(self.objects_left_graspable)
        self.objects_left = [{"name": str(o["name"]), **{k: _float_or_nan(o[k]) for k in LEFT_OBJECT_FIELDS}}
                             for o in self.objects_left]
        self.scenario = dict(self.scenario)
        self.methods = {str(k): str(v) for k, v in dict(self.methods).items()}
        for name in ("objects_present", "objects_removed", "attempts", "successes"):
            value = int(getattr(self, name))
            if value < 0:
                raise ValueError(f"EpisodeRecord.{name} must be >= 0, got {value} (episode {self.episode})")
            setattr(self, name, value)
        if self.objects_removed > self.objects_present:
            raise ValueError(f"EpisodeRecord: objects_removed {self.objects_removed} > objects_present "
                             f"{self.objects_present} (episode {self.episode})")
        if self.stop_reason not in STOP_REASONS:
            raise ValueError(f"EpisodeRecord.stop_reason must be one of {STOP_REASONS}, got {self.stop_reason!r}")
        self.wall_time_s = _float_or_nan(self.wall_time_s)
        self.message = str(self.message)

    @property
    def declutter_rate(self) -> float:
        """objects_removed / objects_present of this episode (NaN with no objects)."""
        return _ratio(self.objects_removed, self.objects_present)


# ================================================================================================ metrics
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
      out, as robot papers count them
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


# ================================================================================================ formatting
def _num(value: Any) -> float:
    """A metric value as float, NaN for None / missing."""
    try:
        return _float_or_nan(value)
    except (TypeError, ValueError):
        return _NAN


def _fmt(value: Any, digits: int = 2) -> str:
    x = _num(value)
    return f"{x:.{digits}f}" if math.isfinite(x) else "n/a"


def _pct(value: Any) -> str:
    x = _num(value)
    return f"{100.0 * x:.1f}" if math.isfinite(x) else "n/a"


def _cell(text: Any) -> str:
    """Text safe inside a Markdown table cell."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def _md_table(header: Sequence[str], body: Iterable[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(_cell(h) for h in header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in body]
    return "\n".join(lines) + "\n"


def top_failure_reasons(metrics: Mapping[str, Any], count: int = 3) -> str:
    """'reason (n), reason (n)' of the most frequent failure reasons; '-' when none."""
    reasons = metrics.get("failure_reasons") or {}
    ordered = sorted(reasons.items(), key=lambda kv: (-int(kv[1]), kv[0]))[:count]
    return ", ".join(f"{k} ({int(v)})" for k, v in ordered) or "-"


def metrics_markdown(metrics: Mapping[str, Any]) -> str:
    """A two-column Markdown table (metric, value) of an :func:`episode_metrics` dict."""
    plan = metrics.get("planning_time_s") or {}
    execution = metrics.get("execution_time_s") or {}
    wall = metrics.get("wall_time_per_attempt_s") or {}
    rows = [
        ("episodes", metrics.get("episodes", 0)),
        ("attempts", metrics.get("attempts", 0)),
        ("successes", metrics.get("successes", 0)),
        ("GSR %", _pct(metrics.get("gsr"))),
        ("GSR % of executed grasps (planning failures)",
         f"{_pct(metrics.get('gsr_executed'))} ({metrics.get('planning_failures', 0)})"),
        ("objects present / removed", f"{metrics.get('objects_present', 0)} / {metrics.get('objects_removed', 0)}"),
        ("DR % (pooled)", _pct(metrics.get("dr"))),
        ("DR % (mean per episode)", _pct(metrics.get("dr_mean_per_episode"))),
        ("DR % of graspable objects", _pct(metrics.get("dr_graspable"))),
        ("OS mean (n)", f"{_fmt(metrics.get('os_mean'), 3)} ({metrics.get('os_count', 0)})"),
        ("OE mean (n)", f"{_fmt(metrics.get('oe_mean'), 3)} ({metrics.get('oe_count', 0)})"),
        ("planning s (mean / median)", f"{_fmt(plan.get('mean'))} / {_fmt(plan.get('median'))}"),
        ("execution s (mean / median)", f"{_fmt(execution.get('mean'))} / {_fmt(execution.get('median'))}"),
        ("wall s per attempt (mean / median / p90)",
         f"{_fmt(wall.get('mean'))} / {_fmt(wall.get('median'))} / {_fmt(wall.get('p90'))}"),
    ]
    for stage, value in (metrics.get("stage_time_s") or {}).items():
        rows.append((f"stage {stage} s (mean)", _fmt(value)))
    reasons = metrics.get("failure_reasons") or {}
    rows.append(("failure reasons", ", ".join(f"{k} ({v})" for k, v in reasons.items()) or "-"))
    stops = metrics.get("stop_reasons") or {}
    rows.append(("stop reasons", ", ".join(f"{k} ({v})" for k, v in stops.items()) or "-"))
    return _md_table(("metric", "value"), rows)


def episodes_markdown(episodes: Sequence[EpisodeRecord]) -> str:
    """A Markdown table with one row per episode: its seed, stop reason, counts and the objects left on the table
    (name, footprint width, world x, y), when known."""
    header = ("ep", "seed", "stop", "attempts", "successes", "removed / present", "left on the table")
    body = [(e.episode, e.scenario.get("seed", ""), e.stop_reason, e.attempts, e.successes,
             f"{e.objects_removed} / {e.objects_present}",
             ", ".join(f"{o['name']} {_fmt(100.0 * o['footprint_width_m'], 1)} cm at ({_fmt(o['x'])}, {_fmt(o['y'])})"
                       for o in e.objects_left) or "-") for e in episodes]
    return _md_table(header, body)


def attempts_markdown(attempts: Sequence[AttemptRecord]) -> str:
    """A Markdown table with one row per attempt."""
    header = ("ep", "#", "object", "id", "q", "width mm", "result", "OS", "OE", "plan s", "exec s", "wall s",
              "objects before -> after", "message")
    body = [(a.episode, a.attempt, a.object_name or "?", a.instance_id, _fmt(a.grasp_quality),
             _fmt(a.grasp_width_m * 1000.0, 1), a.outcome, _fmt(a.os_score, 3), _fmt(a.oe_score, 3),
             _fmt(a.planning_time_s), _fmt(a.execution_time_s), _fmt(a.wall_time_s),
             f"{a.objects_on_table_before} -> {a.objects_on_table_after}", a.message) for a in attempts]
    return _md_table(header, body)


def markdown_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The benchmark table: one Markdown row per benchmark row ({'label', 'scenario', 'robot', 'methods',
    'metrics'}); percentages with one decimal, 'n/a' for NaN / missing values."""
    header = ("label", "scenario", "robot", "episodes", "attempts", "GSR %", "GSR % executed", "DR %",
              "DR % graspable", "OS", "OE", "planning s", "wall s per attempt", "top failure reasons")
    body = []
    for row in rows:
        m = row.get("metrics") or {}
        body.append((row.get("label", ""), row.get("scenario", ""), row.get("robot", ""), m.get("episodes", 0),
                     m.get("attempts", 0), _pct(m.get("gsr")), _pct(m.get("gsr_executed")), _pct(m.get("dr")),
                     _pct(m.get("dr_graspable")),
                     _fmt(m.get("os_mean"), 3),
                     _fmt(m.get("oe_mean"), 3), _fmt((m.get("planning_time_s") or {}).get("mean")),
                     _fmt((m.get("wall_time_per_attempt_s") or {}).get("mean"), 1), top_failure_reasons(m)))
    return _md_table(header, body)


# ================================================================================================ images
def _rgb_to_bgr(image: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(image[..., ::-1])


def _as_rgb(key: str, image: np.ndarray) -> np.ndarray:
    """An image to save as RGB uint8: (H, W, 3) uint8 as is, (H, W) float depth (m) colourised, (H, W) integer
    instance labels colourised, (H, W) bool masks as black / white."""
    from graspseg_ros.visualization import colourise_depth, colourise_labels

    arr = np.asarray(image)
    if arr.ndim == 3 and arr.shape[2] == 3 and arr.dtype == np.uint8:
        return arr
    if arr.ndim == 2 and arr.size:
        if arr.dtype == np.bool_:
            return np.repeat((arr.astype(np.uint8) * 255)[..., None], 3, axis=2)
        if np.issubdtype(arr.dtype, np.floating):
            return colourise_depth(arr.astype(np.float32))
        if np.issubdtype(arr.dtype, np.integer):
            if arr.min() < 0:
                raise ValueError(f"image {key!r}: label images must be >= 0, got min {arr.min()}")
            return colourise_labels(arr.astype(np.int64))
    raise ValueError(f"image {key!r}: expected RGB uint8 (H, W, 3), float depth (H, W), integer labels (H, W) or a "
                     f"bool mask (H, W); got {arr.dtype} {arr.shape}")


def attempt_image_name(episode: int, attempt: int, key: str) -> str:
    """Relative path (posix) of an attempt image: attempts/ep{E:02d}_att{A:02d}_{key}.png."""
    if not _KEY_PATTERN.match(key):
        raise ValueError(f"image key {key!r} must be letters, digits, '_' or '-' (it becomes part of a file name)")
    return f"{ATTEMPT_IMAGE_DIR}/ep{int(episode):02d}_att{int(attempt):02d}_{key}.png"


def save_attempt_images(folder: str | Path, episode: int, attempt: int,
                        images: Mapping[str, np.ndarray]) -> dict[str, str]:
    """Writes the images of one attempt as PNG under folder/attempts/ and returns {key: path relative to folder}
    in the order given. RGB uint8 (H, W, 3) images are written as they are (converted to BGR for OpenCV); float
    depth (H, W, m, NaN invalid) is colourised first (:func:`graspseg_ros.visualization.colourise_depth`), integer
    (H, W) images are treated as instance labels and bool (H, W) as masks. ValueError for other images or keys that
    are not file-name safe; OSError when a file cannot be written."""
    root = Path(folder)
    (root / ATTEMPT_IMAGE_DIR).mkdir(parents=True, exist_ok=True)
    out: dict[str, str] = {}
    for key, image in images.items():
        rel = attempt_image_name(episode, attempt, key)
        rgb = _as_rgb(key, image)
        if not cv2.imwrite(str(root / rel), _rgb_to_bgr(rgb)):
            raise OSError(f"could not write {root / rel}")
        out[key] = rel
    return out


def draw_grasp(rgb: np.ndarray, center_u: float, center_v: float, angle: float, rect_width: float,
               rect_height: float, colour: tuple[int, int, int] = (0, 255, 0), jaw_thickness: int = 3,
               side_thickness: int = 1) -> np.ndarray:
    """A copy of the RGB uint8 (H, W, 3) image with the grasp rectangle drawn in ``colour`` (RGB).

    Centre (u, v) px (u = column, v = row), ``angle`` (rad) of the closing axis from +u towards +v,
    ``rect_width`` (px) along the closing axis (the opening), ``rect_height`` (px) the jaw size. The two jaw lines
    (the sides at -/+ rect_width/2 along the closing axis, :meth:`GraspRectangle.corners` 0-3 and 1-2) are drawn
    ``jaw_thickness`` px thick, the other two sides ``side_thickness`` px.
    """
    arr = np.asarray(rgb)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        raise ValueError(f"draw_grasp needs an RGB uint8 (H, W, 3) image, got {arr.dtype} {arr.shape}")
    if jaw_thickness < 1 or side_thickness < 1:
        raise ValueError(f"line thicknesses must be >= 1 px, got {jaw_thickness}, {side_thickness}")
    rect = GraspRectangle(float(center_u), float(center_v), float(angle), float(rect_width), float(rect_height))
    corners = [tuple(int(round(c)) for c in p) for p in rect.corners()]
    out = arr.copy()
    col = tuple(int(c) for c in colour)
    for i, j, thickness in ((0, 1, side_thickness), (3, 2, side_thickness), (0, 3, jaw_thickness),
                            (1, 2, jaw_thickness)):
        cv2.line(out, corners[i], corners[j], col, int(thickness), cv2.LINE_8)
    return out


# ------------------------------------------------------------------------------------------------ contact sheet
_SHEET_BG = (32, 32, 32)
_CAPTION_H = 24
_GAP = 4
_MIN_SHEET_W = 360
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _ascii(text: str) -> str:
    """Hershey fonts draw ASCII only."""
    return text.encode("ascii", "replace").decode("ascii")


def attempt_caption(att: AttemptRecord) -> str:
    """'ep E #A: object, q=0.87, success' (or the failure reason instead of 'success')."""
    name = att.object_name or (f"id {att.instance_id}" if att.instance_id >= 0 else "?")
    return f"ep {att.episode} #{att.attempt}: {name}, q={_fmt(att.grasp_quality)}, {att.outcome}"


def _read_rgb(path: Path) -> np.ndarray | None:
    if not path.is_file():
        return None
    try:
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    except (cv2.error, OSError):
        bgr = None
    if bgr is None or bgr.size == 0:
        return None
    return bgr[..., ::-1]


def _tile(image: np.ndarray, key: str, height: int) -> np.ndarray:
    h, w = image.shape[:2]
    width = max(1, int(round(w * height / h)))
    tile = np.ascontiguousarray(cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA))
    cv2.putText(tile, _ascii(key), (3, height - 5), _FONT, 0.4, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(tile, _ascii(key), (3, height - 5), _FONT, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return tile


def _attempt_row(folder: Path, att: AttemptRecord, height: int) -> tuple[str, list[np.ndarray]]:
    tiles = []
    for key, rel in att.images.items():
        image = _read_rgb(folder / rel)
        if image is None:
            warnings.warn(f"contact sheet: skipping missing or unreadable image {folder / rel} "
                          f"(episode {att.episode}, attempt {att.attempt}, key {key!r})", RuntimeWarning, stacklevel=3)
            continue
        tiles.append(_tile(image, key, height))
    caption = attempt_caption(att) + ("" if tiles else " (no images)")
    return caption, tiles


def build_contact_sheet(folder: str | Path, attempts: Sequence[AttemptRecord], row_height: int = 160,
                        max_rows: int = 150) -> np.ndarray | None:
    """RGB uint8 contact sheet of the attempts' images (paths relative to ``folder``): one row per attempt with a
    caption (:func:`attempt_caption`, green for success, red for failure) above its images in the order of the
    ``images`` keys, each scaled to ``row_height`` px. Missing / unreadable images are skipped with a
    RuntimeWarning. Only the first ``max_rows`` attempts are shown (a warning says so). None without attempts."""
    if row_height < 8 or max_rows < 1:
        raise ValueError(f"need row_height >= 8 px and max_rows >= 1, got {row_height}, {max_rows}")
    if not attempts:
        return None
    if len(attempts) > max_rows:
        warnings.warn(f"contact sheet: showing the first {max_rows} of {len(attempts)} attempts", RuntimeWarning,
                      stacklevel=2)
    root = Path(folder)
    rows = [(att, *_attempt_row(root, att, row_height)) for att in attempts[:max_rows]]
    widths = [sum(t.shape[1] for t in tiles) + _GAP * (len(tiles) + 1) for _, _, tiles in rows]
    text_widths = [cv2.getTextSize(_ascii(c), _FONT, 0.5, 1)[0][0] + 2 * _GAP for _, c, _ in rows]
    sheet_w = max([_MIN_SHEET_W] + widths + text_widths)
    heights = [_CAPTION_H + (row_height + _GAP if tiles else 0) for _, _, tiles in rows]
    sheet = np.full((sum(heights) + _GAP, sheet_w, 3), _SHEET_BG, np.uint8)
    y = _GAP
    for (att, caption, tiles), h in zip(rows, heights):
        colour = (120, 230, 120) if att.success else (255, 110, 110)
        cv2.putText(sheet, _ascii(caption), (_GAP, y + _CAPTION_H - 8), _FONT, 0.5, colour, 1, cv2.LINE_AA)
        x = _GAP
        for tile in tiles:
            sheet[y + _CAPTION_H:y + _CAPTION_H + row_height, x:x + tile.shape[1]] = tile
            x += tile.shape[1] + _GAP
        y += h
    return sheet


def _placeholder(text: str, size: tuple[int, int] = (80, _MIN_SHEET_W)) -> np.ndarray:
    img = np.full(size + (3,), _SHEET_BG, np.uint8)
    cv2.putText(img, _ascii(text), (10, size[0] // 2 + 5), _FONT, 0.5, (220, 220, 220), 1, cv2.LINE_AA)
    return img


def write_contact_sheet(path: str | Path, folder: str | Path, attempts: Sequence[AttemptRecord],
                        row_height: int = 160, max_rows: int = 150) -> None:
    """Writes :func:`build_contact_sheet` as a PNG (a placeholder image when there are no attempts)."""
    sheet = build_contact_sheet(folder, attempts, row_height, max_rows)
    if sheet is None:
        sheet = _placeholder("no attempts")
    if not cv2.imwrite(str(path), _rgb_to_bgr(sheet)):
        raise OSError(f"could not write {path}")


# ================================================================================================ plots
def _figure(width_in: float, height_in: float) -> Any:
    """A matplotlib Figure drawn by the Agg canvas (no pyplot, no global backend state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def plot_success_per_attempt(path: str | Path, attempts: Sequence[AttemptRecord], title: str = "") -> None:
    """Cumulative GSR (%) over the attempts in run order, a green dot per success and a red cross per failure,
    dotted lines where a new episode starts."""
    fig = _figure(max(6.0, min(16.0, 0.15 * len(attempts) + 4.0)), 3.6)
    ax = fig.add_subplot(1, 1, 1)
    if attempts:
        x = np.arange(1, len(attempts) + 1)
        ok = np.array([a.success for a in attempts])
        cum = 100.0 * np.cumsum(ok) / x
        ax.plot(x, cum, color="tab:blue", lw=1.5, label="cumulative GSR")
        ax.scatter(x[ok], cum[ok], color="tab:green", marker="o", zorder=3, label="success")
        ax.scatter(x[~ok], cum[~ok], color="tab:red", marker="x", zorder=3, label="failure")
        for i in range(1, len(attempts)):
            if attempts[i].episode != attempts[i - 1].episode:
                ax.axvline(i + 0.5, color="grey", ls=":", lw=1)
        ax.set_xlim(0.5, len(attempts) + 0.5)
        ax.legend(loc="lower right", fontsize=8)
    else:
        ax.text(0.5, 0.5, "no attempts", ha="center", va="center", transform=ax.transAxes)
    ax.set_ylim(-2, 102)
    ax.set_xlabel("attempt (run order)")
    ax.set_ylabel("cumulative GSR %")
    ax.set_title(title or "grasp success over attempts")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(str(path))


def plot_stage_times(path: str | Path, attempts: Sequence[AttemptRecord], title: str = "") -> None:
    """Stacked bars of the stage times (s) per attempt; 'other' (grey) is the rest of the attempt's wall time."""
    fig = _figure(max(7.0, min(17.0, 0.25 * len(attempts) + 5.0)), 3.8)
    ax = fig.add_subplot(1, 1, 1)
    stages = stage_names(attempts)
    if attempts:
        x = np.arange(len(attempts))
        bottom = np.zeros(len(attempts))
        cmap = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive",
                "tab:cyan", "tab:red")
        for k, stage in enumerate(stages):
            vals = np.nan_to_num(np.array([a.stage_times_s.get(stage, 0.0) for a in attempts], float), nan=0.0)
            ax.bar(x, vals, bottom=bottom, color=cmap[k % len(cmap)], label=stage)
            bottom += vals
        walls = np.array([a.wall_time_s for a in attempts], float)
        other = np.where(np.isfinite(walls), np.maximum(walls - bottom, 0.0), 0.0)
        if np.any(other > 0):
            ax.bar(x, other, bottom=bottom, color="lightgrey", label="other")
        if len(attempts) <= 40:
            ax.set_xticks(x)
            ax.set_xticklabels([f"{a.episode}.{a.attempt}" for a in attempts], rotation=90, fontsize=7)
        if stages or np.any(other > 0):
            ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    else:
        ax.text(0.5, 0.5, "no attempts", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("attempt (episode.attempt)")
    ax.set_ylabel("wall time s")
    ax.set_title(title or "stage times per attempt")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(str(path))


def plot_benchmark(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Grouped bars of GSR % and DR % per benchmark row (NaN drawn as a missing bar)."""
    fig = _figure(max(6.0, min(18.0, 1.2 * len(rows) + 3.0)), 4.0)
    ax = fig.add_subplot(1, 1, 1)
    if rows:
        x = np.arange(len(rows))
        gsr = np.array([100.0 * _num((r.get("metrics") or {}).get("gsr")) for r in rows])
        dr = np.array([100.0 * _num((r.get("metrics") or {}).get("dr")) for r in rows])
        for offset, vals, name, colour in ((-0.2, gsr, "GSR %", "tab:blue"), (0.2, dr, "DR %", "tab:orange")):
            heights = np.nan_to_num(vals, nan=0.0)
            bars = ax.bar(x + offset, heights, width=0.4, label=name, color=colour)
            for bar, v in zip(bars, vals):
                ax.text(bar.get_x() + bar.get_width() / 2, bar.get_height() + 1,
                        f"{v:.0f}" if math.isfinite(v) else "n/a", ha="center", va="bottom", fontsize=7)
        ax.set_xticks(x)
        ax.set_xticklabels([str(r.get("label", "")) for r in rows], rotation=30, ha="right", fontsize=8)
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no rows", ha="center", va="center", transform=ax.transAxes)
    ax.set_ylim(0, 110)
    ax.set_ylabel("%")
    ax.set_title("declutter benchmark: GSR and DR")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(str(path))


# ================================================================================================ run folder
_CSV_SCALARS = [f.name for f in fields(AttemptRecord) if f.name not in ("stage_times_s", "images")]


def _csv_value(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return ""
    return value


def write_attempts_csv(path: str | Path, attempts: Sequence[AttemptRecord]) -> None:
    """One row per attempt: the scalar fields, a column stage_<name>_s per stage (empty when absent or NaN) and
    ``images`` as 'key=path' joined by ';'."""
    stages = stage_names(attempts)
    header = _CSV_SCALARS + [f"stage_{s}_s" for s in stages] + ["images"]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for att in attempts:
            row = [_csv_value(getattr(att, name)) for name in _CSV_SCALARS]
            row += [_csv_value(att.stage_times_s.get(s, _NAN)) for s in stages]
            row.append(";".join(f"{k}={v}" for k, v in att.images.items()))
            writer.writerow(row)


def _write_json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(_json_safe(data), indent=2, allow_nan=False) + "\n", encoding="utf-8")


def write_run_folder(folder: str | Path, episodes: Sequence[EpisodeRecord], attempts: Sequence[AttemptRecord],
                     title: str = "") -> dict[str, Any]:
    """Writes the report of a run into ``folder`` (created if needed) and returns its :func:`episode_metrics`.

    Files: summary.json ({'title', 'metrics', 'episodes', 'attempts'}, strict JSON with NaN as null),
    attempts.csv (:func:`write_attempts_csv`), summary.md (metrics table, one row per episode, one per attempt),
    success_per_attempt.png, stage_times.png and contact_sheet.png (from the attempts' images, paths relative to
    ``folder``; missing images are skipped with a warning). Every file is written even for an empty run.
    """
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    metrics = episode_metrics(episodes, attempts)
    _write_json(root / SUMMARY_JSON, {"title": title, "metrics": metrics,
                                      "episodes": [e.to_dict() for e in episodes],
                                      "attempts": [a.to_dict() for a in attempts]})
    write_attempts_csv(root / ATTEMPTS_CSV, attempts)
    md = [f"# {title or 'Declutter run'}\n", "## Metrics\n", metrics_markdown(metrics),
          "\nGSR = successful attempts / attempts. DR = objects carried off the table by successful grasps / objects "
          "present at the start (pooled over episodes; knocked-off objects are not removed).\n",
          "\n## Episodes\n", episodes_markdown(episodes), "\n## Attempts\n", attempts_markdown(attempts)]
    (root / SUMMARY_MD).write_text("\n".join(md), encoding="utf-8")
    plot_success_per_attempt(root / SUCCESS_PLOT, attempts, title)
    plot_stage_times(root / STAGE_PLOT, attempts, title)
    write_contact_sheet(root / CONTACT_SHEET, root, attempts)
    return metrics


def load_run_folder(folder: str | Path) -> tuple[list[EpisodeRecord], list[AttemptRecord]]:
    """The episode and attempt records of a run folder written by :func:`write_run_folder` (from summary.json)."""
    path = Path(folder) / SUMMARY_JSON
    if not path.is_file():
        raise FileNotFoundError(f"no {SUMMARY_JSON} in run folder {folder}")
    data = json.loads(path.read_text(encoding="utf-8"))
    if not isinstance(data, dict) or "episodes" not in data or "attempts" not in data:
        raise ValueError(f"{path} is not a declutter run summary (needs 'episodes' and 'attempts')")
    return ([EpisodeRecord.from_dict(e) for e in data["episodes"]],
            [AttemptRecord.from_dict(a) for a in data["attempts"]])


# ================================================================================================ benchmark
def _methods_text(methods: Any) -> str:
    if isinstance(methods, Mapping):
        return ";".join(f"{k}={v}" for k, v in methods.items())
    return str(methods or "")


def write_benchmark_csv(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """One CSV row per benchmark row: identity columns, counts, rates (fractions, not %), scores and times."""
    header = ["label", "scenario", "robot", "methods", "episodes", "attempts", "successes", "gsr", "gsr_executed",
              "planning_failures", "objects_present",
              "objects_removed", "dr", "dr_mean_per_episode", "os_mean", "os_count", "oe_mean", "oe_count",
              "planning_time_mean_s", "planning_time_median_s", "wall_time_per_attempt_mean_s",
              "wall_time_per_attempt_median_s", "wall_time_per_attempt_p90_s", "top_failure_reasons"]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for row in rows:
            m = row.get("metrics") or {}
            plan = m.get("planning_time_s") or {}
            wall = m.get("wall_time_per_attempt_s") or {}
            values = [row.get("label", ""), row.get("scenario", ""), row.get("robot", ""),
                      _methods_text(row.get("methods")), m.get("episodes", 0), m.get("attempts", 0),
                      m.get("successes", 0), _num(m.get("gsr")), _num(m.get("gsr_executed")),
                      m.get("planning_failures", 0), m.get("objects_present", 0),
                      m.get("objects_removed", 0), _num(m.get("dr")), _num(m.get("dr_mean_per_episode")),
                      _num(m.get("os_mean")), m.get("os_count", 0), _num(m.get("oe_mean")), m.get("oe_count", 0),
                      _num(plan.get("mean")), _num(plan.get("median")), _num(wall.get("mean")),
                      _num(wall.get("median")), _num(wall.get("p90")), top_failure_reasons(m, count=5)]
            writer.writerow([_csv_value(v) for v in values])


def write_benchmark_report(folder: str | Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Writes benchmark.json (the rows, NaN as null), benchmark.csv, benchmark.md (:func:`markdown_table`) and
    benchmark.png (:func:`plot_benchmark`) into ``folder``. Each row is {'label': str, 'scenario': str, 'robot':
    str, 'methods': dict, 'metrics': dict from :func:`episode_metrics`}; ValueError for a row without a label or
    metrics."""
    for i, row in enumerate(rows):
        if not isinstance(row, Mapping) or "label" not in row or not isinstance(row.get("metrics"), Mapping):
            raise ValueError(f"benchmark row {i} needs a 'label' and a 'metrics' dict, got {row!r}")
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    _write_json(root / "benchmark.json", {"rows": [dict(r) for r in rows]})
    write_benchmark_csv(root / "benchmark.csv", rows)
    md = ["# Declutter benchmark\n", markdown_table(rows),
          "\nGSR = successful attempts / attempts. DR = objects carried off the table by successful grasps / objects "
          "present at the start (pooled over episodes). OS / OE: means over measured attempts.\n"]
    (root / "benchmark.md").write_text("\n".join(md), encoding="utf-8")
    plot_benchmark(root / "benchmark.png", rows)
