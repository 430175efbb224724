"""Which object each failed attempt was on, tracked across captures, and which object to try next.

Objects are tracked by the world position of their instance's centroid (`ObjectTracks.observe`): a detection joins
the nearest track within ``match_radius_m``; the object of the last failure, if nothing is that near, joins the
nearest free detection within ``moved_radius_m`` (a light object rolls when the jaws close on it). Only the objects
that failed are remembered beyond one observation. The policy
(`choose_object`): objects that failed fewer times first, so the next attempts go to other objects; a retry on the
same object turns the closing axis where a grasp allows; an object that failed ``give_up_after`` times is set aside.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Collection, Sequence

import numpy as np

from graspseg_ros.camera_model import transform_points
from graspseg_ros.tasks.declutter.io import CameraPose, Observation, SeenObject, TaskGrasp
from graspseg_ros.tasks.declutter.rules import NO_RETRY_FAILURES, PLANNING_FAILURES, SYSTEM_FAILURES

RETRY_AXIS_TURN_RAD = math.radians(30.0)  # a retry's closing axis differs from every failed one by at least this
RETRY_APPROACH_TURN_RAD = math.radians(15.0)  # or its approach (from another view) turns at least this far


@dataclass(frozen=True)
class FailedShape:
    """What a grasp did to its object (`grasp_shape`): closing axis (world, horizontal angle mod pi), approach (world
    unit vector) and centre less the object's centroid (world x, y, m; None: the centroid is not known)."""

    axis: float
    approach: np.ndarray
    offset: np.ndarray | None


@dataclass(eq=False)  # a track is itself: compared by identity
class TrackedObject:
    """An object seen in this episode: world position (m) of its last sighting, its failed attempts (numbers and
    reasons, planning failures left out), the closing axes tried on it (world, horizontal angle mod pi) and whether
    it was set aside."""

    key: int
    position: np.ndarray
    attempts: list[int] = field(default_factory=list)
    reasons: list[str] = field(default_factory=list)
    failed_axes: list[float] = field(default_factory=list)
    given_up: bool = False
    failed_grasps: list[FailedShape] = field(default_factory=list)  # of each counted failure

    @property
    def failures(self) -> int:
        return len(self.reasons)

    def report(self) -> dict:
        """The record of a set-aside object (`records.EpisodeRecord.objects_given_up`)."""
        x, y, z = (float(v) for v in self.position)
        return {"object": self.key, "x": x, "y": y, "z": z, "attempts": list(self.attempts),
                "failure_reasons": list(self.reasons)}


def closing_axis_angle(grasp: TaskGrasp, pose: CameraPose | None) -> float:
    """The grasp's closing axis (+y of the grasp frame) as a horizontal angle in the world (rad, mod pi); in the
    camera's image plane where the camera pose is unknown."""
    x, y, z, w = (float(v) for v in grasp.quaternion_xyzw)
    axis = np.array([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)])
    if pose is not None:
        axis = transform_points(axis, np.zeros(3), pose[1])
    return float(math.atan2(axis[1], axis[0]) % math.pi)


def axis_difference(a: float, b: float) -> float:
    """Angle between two undirected axes (rad, 0..pi/2)."""
    d = abs(a - b) % math.pi
    return min(d, math.pi - d)


class ObjectTracks:
    """The objects of one episode and their failures (module docstring)."""

    def __init__(self, match_radius_m: float, moved_radius_m: float, give_up_after: int) -> None:
        self.match_radius, self.moved_radius = float(match_radius_m), float(moved_radius_m)
        self.give_up_after = int(give_up_after)
        self.tracks: list[TrackedObject] = []
        self._last_failed: TrackedObject | None = None
        self._next_key = 1

    def observe(self, observation: Observation, pose: CameraPose | None) -> dict[int, TrackedObject]:
        """The track of each object of ``observation`` with a known centroid, by instance id (new objects get new
        tracks; each track takes at most one object)."""
        seen = [(o.instance_id, np.asarray(o.centroid_m, float)) for o in observation.objects]
        seen = [(i, c) for i, c in seen if np.all(np.isfinite(c))]
        if not seen:
            return {}
        centres = np.array([c for _, c in seen])
        world = transform_points(centres, *pose) if pose is not None else centres
        out: dict[int, TrackedObject] = {}
        taken: set[int] = set()
        # the others first: the object of the last failure is the one likely to have moved, and a neighbour now
        # nearer its old place than it is must keep its own track
        moved = self._last_failed if self._last_failed in self.tracks else None
        for radius, group in ((self.match_radius, [t for t in self.tracks if t is not moved]),
                              (self.moved_radius, [moved] if moved is not None else [])):
            pairs = sorted((float(np.linalg.norm(w - t.position)), k, j)
                           for k, w in enumerate(world) for j, t in enumerate(group))
            used: set[int] = set()
            for distance, k, j in pairs:
                if distance <= radius and k not in taken and j not in used:
                    taken.add(k)
                    used.add(j)
                    out[seen[k][0]] = group[j]
        for k, (instance_id, _) in enumerate(seen):
            if k not in taken:
                out[instance_id] = TrackedObject(key=self._next_key, position=world[k])
                self._next_key += 1
                self.tracks.append(out[instance_id])
            out[instance_id].position = world[k].copy()
        # a track that holds no failure lives for one observation only: kept longer, the track of an object that
        # was taken away or hidden would claim whatever comes to lie where it was (a rolling ball, say)
        current = set(map(id, out.values()))
        self.tracks = [t for t in self.tracks if t.failures or t.failed_axes or id(t) in current]
        return out

    def record(self, track: TrackedObject | None, attempt: int, success: bool, reason: str, axis: float,
               shape: FailedShape | None = None) -> bool:
        """The outcome of an attempt on ``track`` (its grasp's closing axis, `closing_axis_angle`, and what it did to
        the object, `grasp_shape`; None: not known); True when the object is now set aside."""
        if track is None:
            return False
        if success:  # the object is gone
            if track in self.tracks:
                self.tracks.remove(track)
            self._last_failed = None
            return False
        if reason in SYSTEM_FAILURES:  # a node died: says nothing of the object
            return False
        self._last_failed = track
        track.failed_axes.append(axis)
        if reason in PLANNING_FAILURES:  # the arm found no way to it: a matter of that grasp (failures.FailedGrasps)
            return False
        track.attempts.append(int(attempt))
        track.reasons.append(reason)
        if shape is not None and reason not in NO_RETRY_FAILURES:  # a collision is the grasp-level memory's: what
            track.failed_grasps.append(shape)  # the finger met may be taken away (failures.FailedGrasps)
        if not track.given_up and self.give_up_after > 0 and track.failures >= self.give_up_after:
            track.given_up = True
            return True
        return False

    def given_up(self) -> list[TrackedObject]:
        return [t for t in self.tracks if t.given_up]

    def failed(self) -> list[TrackedObject]:
        """The objects with counted failures, set aside or not."""
        return [t for t in self.tracks if t.failures]


@dataclass(frozen=True)
class ObjectChoice:
    """What `choose_object` decided: the objects still worth a grasp (the grasp-level memory picks among them),
    the grasp to try (None: every object with grasps was set aside) and why it differs from the selection ('')."""

    objects: tuple[SeenObject, ...]
    grasp: TaskGrasp | None
    why: str = ""


def grasp_shape(grasp: TaskGrasp, centroid_m: Sequence[float], pose: CameraPose | None) -> FailedShape:
    """What ``grasp`` does to the object whose centroid (camera frame, m) is ``centroid_m``, in the world (in the
    camera frame where ``pose`` is unknown): `FailedShape`."""
    x, y, z, w = (float(v) for v in grasp.quaternion_xyzw)
    approach = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    points = np.array([grasp.position_m, centroid_m], float)
    if pose is not None:
        approach = transform_points(approach, np.zeros(3), pose[1])
        points = transform_points(points, *pose)
    offset = points[0, :2] - points[1, :2] if np.all(np.isfinite(points)) else None
    return FailedShape(closing_axis_angle(grasp, pose), approach / max(float(np.linalg.norm(approach)), 1e-9), offset)


def is_new_retry(grasp: TaskGrasp, centroid_m: Sequence[float], pose: CameraPose | None,
                 failed: Sequence[FailedShape], shift_m: float) -> bool:
    """Whether ``grasp`` changes what failed on its object: against each failed grasp, its closing axis turns by
    `RETRY_AXIS_TURN_RAD` or more, its approach by `RETRY_APPROACH_TURN_RAD` or more, or its centre lies ``shift_m``
    or more from the failed one's, relative to the object (a failure of unknown offset is not compared by it)."""
    shape = grasp_shape(grasp, centroid_m, pose)
    for f in failed:
        if axis_difference(shape.axis, f.axis) >= RETRY_AXIS_TURN_RAD:
            continue
        if math.acos(float(np.clip(shape.approach @ f.approach, -1.0, 1.0))) >= RETRY_APPROACH_TURN_RAD:
            continue
        if shape.offset is not None and f.offset is not None and \
                float(np.linalg.norm(shape.offset - f.offset)) >= shift_m:
            continue
        return False
    return True


def same_grasp(a: TaskGrasp, b: TaskGrasp, tolerance: float = 1e-6) -> bool:
    """Whether ``a`` and ``b`` are one grasp (the selection's copy of a grasp of the per-object list): the same
    instance, position and orientation."""
    return a.instance_id == b.instance_id and bool(
        np.allclose(a.position_m, b.position_m, atol=tolerance, rtol=0.0)
        and np.allclose(a.quaternion_xyzw, b.quaternion_xyzw, atol=tolerance, rtol=0.0))


def choose_object(observation: Observation, tracks: dict[int, TrackedObject], selected: TaskGrasp,
                  pose: CameraPose | None, skip: Collection[int] = (), retry_shift_m: float = 0.0) -> ObjectChoice:
    """The object to try and its grasp: among the objects with grasps that were not set aside (nor in ``skip``, by
    instance id), those that failed the fewest times; the selection's own grasp when it is on one of them, else the
    best grasp of the best of them. On an object that failed before, with ``retry_shift_m`` > 0, only grasps that
    change what failed (`is_new_retry`) count, and an object with none waits for another view (trying the same again
    changes nothing); a grasp whose closing axis turns at least `RETRY_AXIS_TURN_RAD` from every failed one first."""

    def failures(o: SeenObject) -> int:
        track = tracks.get(o.instance_id)
        return 0 if track is None else track.failures

    def set_aside(o: SeenObject) -> bool:
        return o.instance_id in tracks and tracks[o.instance_id].given_up

    def new_grasps(o: SeenObject) -> tuple[TaskGrasp, ...]:
        track = tracks.get(o.instance_id)
        if track is None or not track.failed_grasps or retry_shift_m <= 0:
            return tuple(o.grasps)
        return tuple(g for g in o.grasps if is_new_retry(g, o.centroid_m, pose, track.failed_grasps, retry_shift_m))

    with_grasps = [o for o in observation.objects if o.grasps and o.instance_id not in skip]
    open_objects = [o for o in with_grasps if not set_aside(o)]
    fresh = [SeenObject(o.instance_id, o.centroid_m, new_grasps(o)) for o in open_objects]
    stale = [o.instance_id for o in fresh if not o.grasps]
    open_objects = [o for o in fresh if o.grasps]
    if not open_objects:
        why = ("every object with grasps here was set aside or has only grasps like those that failed on it "
               f"(instances {stale})" if stale else "every object with grasps here was set aside")
        return ObjectChoice((), None, why if with_grasps else "")
    fewest = min(failures(o) for o in open_objects)
    allowed = tuple(o for o in open_objects if failures(o) == fewest)
    on = next((o for o in allowed if o.instance_id == selected.instance_id), None)
    why = ""
    if on is None:
        on = max(allowed, key=lambda o: o.grasps[0].quality)
        why = f"instance {selected.instance_id} failed before; trying instance {on.instance_id}, which failed less"
    grasp = on.grasps[0]
    if on.instance_id == selected.instance_id:
        if any(same_grasp(g, selected) for g in on.grasps):
            grasp = selected
        else:
            why = f"instance {on.instance_id} failed before; retrying it with another grasp"
    track = tracks.get(on.instance_id)
    if track is not None and track.failed_axes:
        turned = [g for g in on.grasps if all(axis_difference(closing_axis_angle(g, pose), a) >= RETRY_AXIS_TURN_RAD
                                              for a in track.failed_axes)]
        if turned and not any(g is grasp for g in turned):
            grasp = turned[0]
            why = why or f"instance {on.instance_id} failed before; retrying it with the closing axis turned"
    return ObjectChoice(allowed, grasp, why)


def restricted(observation: Observation, objects: Sequence[SeenObject], grasp: TaskGrasp) -> Observation:
    """``observation`` with only ``objects`` and ``grasp`` as its selection."""
    return Observation(observation.capture, tuple(objects), grasp)


def why_left(xy: Sequence[float], footprint_width_m: float, graspable_width_m: float,
             tracks: Sequence[TrackedObject], radius_m: float = 0.05) -> str:
    """Why an object was still on the table at the end (world x, y in m; the ground truth's footprint): set aside
    (a set-aside object of ``tracks`` within ``radius_m``), failed with no other grasp to try (another object of
    ``tracks`` with failures, `ObjectTracks.failed`), too wide for a top-down grasp, or else no grasp
    from any view."""
    for track in sorted(tracks, key=lambda t: not t.given_up):
        if float(np.hypot(*(np.asarray(xy[:2], float) - track.position[:2]))) <= radius_m:
            times = f"{track.failures} failure{'' if track.failures == 1 else 's'}"
            return f"set aside after {times}" if track.given_up else f"{times}, no grasp unlike the failed ones"
    if footprint_width_m > graspable_width_m:
        return "wider than the hand opens"
    return "no grasp from any view"
