"""`graspseg-gen-grasps`: physically validated grasp labels for training and scoring a grasp net (Jacquard-like).

Every scene is a fresh pybullet DIRECT world (the default table, top at z = 0, and the bin) with 1-15 objects of one
split of the object catalogue, dropped into a pile or packed upright. It is seen from ``views_per_scene`` cameras
placed like an eye-in-hand camera above the table (0.35-0.7 m from a point near the objects, tilted 0-25 degrees
from straight down, random roll), rendered with TinyRenderer (depth, instances, 3-class semantics).

Grasp candidates come from the scene geometry, per object visible in some view (pybullet ray casts):

- *antipodal*: an approach direction within ``max_approach_tilt_deg`` of straight down, a point on the object's top
  surface (a ray cast along the approach), the TCP ``depth_range`` below it (fingertips kept above the table), a
  random closing direction perpendicular to the approach; rays along the closing axis from outside the object
  towards the TCP line, over the finger area (JAW_LEVELS x JAW_LATERALS), find how far it reaches towards each jaw;
  kept when both rays on the TCP line hit it, its extent is at most ``max_opening - 2 side_clearance`` and the
  surface normals at the outermost contacts lie within ``friction_cone_deg`` of the closing axis. The TCP is then
  centred between the contacts; the jaws open to contact width + ``open_margin`` (capped);
- *perturbed*: an antipodal candidate turned about the approach by 25-90 degrees and shifted sideways (near misses);
- *random*: a surface point, approach, depth and closing direction with no test; the jaws open to twice the
  object's larger reach from the TCP line + ``open_margin`` (capped), fully when the line misses the object.
  ``min_trials_per_object`` tops an object's candidates up with more random ones when the antipodal test passes
  few of its proposals (objects near the hand's opening, mostly), so that such objects get tried often enough for
  their few successes to be found (Jacquard tries random grasps for the same reason).

Each candidate is tried with the floating Panda hand (sim_bridge.floating_gripper: pre-grasp 10 cm back, approach,
close with 40 N per finger, lift 15 cm, shake), always from the same saved world state. Successes and failures are
kept. Every view stores the trials whose TCP projects inside the image, as image rectangles (centre, angle of the
closing axis, opening and jaw size in pixels) plus the 3D grasp in the camera frame; see
graspseg_ros.grasping.grasp_maps.GraspLabels for the arrays and docs/grasp_labels.md for the format.

Reproducibility (as sim_bridge.datasets.uois): scene ``s`` depends only on (seed, s); shard ``k`` holds views
[k * shard_size, (k + 1) * shard_size) and is written atomically with fixed zip timestamps, so runs give
byte-identical shards whatever the number of workers, and ``resume`` skips the shards already on disk.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from graspseg_ros.segmentation import data as sd
from graspseg_ros.camera_model import CameraIntrinsics, invert_pose, matrix_to_quaternion
from graspseg_ros.grasping.grasp_maps import CANDIDATE_KINDS, GraspLabels
from graspseg_ros.grasping.rectangles import DEFAULT_JAW_SIZE_M, Grasp3D, grasp_to_rectangle, transform_grasp
from sim_bridge.floating_gripper import OUTCOMES, GripperConfig, TrialConfig
from sim_bridge.datasets.uois import SOURCE_CHOICES, SPLIT_CHOICES, check_dataset_params, parse_size
from sim_bridge.datasets.worker_pool import exit_on_sigterm, spawn_pool

LOG = logging.getLogger(__name__)

GENERATOR_VERSION = 1
GRASP_FORMAT_VERSION = 1
MAX_VIEW_TRIES = 10
MAX_SCENE_TRIES = 3
ANTIPODAL, PERTURBED, RANDOM = range(len(CANDIDATE_KINDS))
FINGERTIP_BEYOND_TCP = 0.0538 - 0.045  # m: the pad tips reach this far past the TCP along the approach
FINGER_HALF_WIDTH = 0.0105  # m: half the fingers' extent along the grasp x axis
FINGERTIP_THICKNESS = 0.0143  # m: the tip's extent behind the pad face (along the closing axis)
_SCENE_SALT = 0x6A5B
# CandidateParams fields added after data sets were made, with the value that behaves as before they existed
_LATER_CANDIDATE_PARAMS = {"min_trials_per_object": 0}


# ------------------------------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class GraspSceneRandomization:
    """Scene and camera ranges (uniform). Lengths in m, angles in degrees.

    num_objects: inclusive range; pile_probability: chance of a pile (else packed); spawn_half_extent: half size of
    the spawn area per axis; drop_height; object_scale: per-scene factor on every object's size; settle_time (s);
    camera_distance: to the look-at point; max_tilt_deg: optical axis vs straight down; look_at_jitter: std (xy).
    """

    num_objects: tuple[int, int] = (1, 15)
    pile_probability: float = 0.5
    spawn_half_extent: tuple[float, float] = (0.06, 0.2)
    drop_height: tuple[float, float] = (0.05, 0.15)
    object_scale: tuple[float, float] = (0.8, 1.2)
    settle_time: float = 2.0
    camera_distance: tuple[float, float] = (0.35, 0.7)
    max_tilt_deg: float = 25.0
    look_at_jitter: float = 0.03

    def __post_init__(self) -> None:
        lo, hi = self.num_objects
        if int(lo) != lo or int(hi) != hi or not 1 <= lo <= hi <= 100:
            raise ValueError(f"num_objects must be integers with 1 <= low <= high <= 100, got {self.num_objects}")
        for name in ("spawn_half_extent", "drop_height", "object_scale", "camera_distance"):
            a, b = getattr(self, name)
            if not (0 < a <= b and math.isfinite(b)):
                raise ValueError(f"{name} must satisfy 0 < low <= high, got {(a, b)}")
        if not 0.0 <= self.pile_probability <= 1.0:
            raise ValueError(f"pile_probability must be in [0, 1], got {self.pile_probability}")
        if not 0.0 <= self.max_tilt_deg < 90.0 or self.settle_time < 0 or self.look_at_jitter < 0:
            raise ValueError("need 0 <= max_tilt_deg < 90, settle_time >= 0 and look_at_jitter >= 0")

    def camera_randomization(self) -> Any:
        """The uois_data.SceneRandomization that sample_camera reads (distance, tilt, jitter)."""
        from sim_bridge.datasets.uois import SceneRandomization

        return SceneRandomization(camera_distance=self.camera_distance, max_tilt_deg=self.max_tilt_deg,
                                  look_at_jitter=self.look_at_jitter)


@dataclass(frozen=True)
class CandidateParams:
    """How many candidates of each kind per object, and the geometry of the antipodal sampler (m, degrees).

    proposals_per_object: surface points / directions drawn per object (antipodal ones are picked from them);
    max_trials_per_scene: objects (in random order) stop getting candidates beyond this many trials;
    depth_range: TCP depth below the surface point along the approach; fingertip_clearance: least height of the
    pad tips above the table; side_clearance: free space each side between an open jaw and a contact;
    open_margin: opening = contact width + this (capped at the gripper's maximum); perturb_angle_deg: turn of a
    perturbed candidate; perturb_shift: its largest sideways shift; min_pixels: an object needs this many visible
    pixels in some view to get candidates (0 = max(20, 5e-4 W H)); min_trials_per_object: random candidates are
    added beyond ``random_per_object`` until the object has this many candidates in all (as far as its proposals
    that hit it allow; 0 = no top-up).
    """

    antipodal_per_object: int = 6
    perturbed_per_object: int = 2
    random_per_object: int = 2
    proposals_per_object: int = 96
    max_trials_per_scene: int = 120
    max_approach_tilt_deg: float = 20.0
    friction_cone_deg: float = 20.0
    depth_range: tuple[float, float] = (0.008, 0.035)
    fingertip_clearance: float = 0.002
    side_clearance: float = 0.003
    open_margin: float = 0.02
    perturb_angle_deg: tuple[float, float] = (25.0, 90.0)
    perturb_shift: float = 0.015
    min_pixels: int = 0
    min_trials_per_object: int = 0

    def __post_init__(self) -> None:
        for name in ("antipodal_per_object", "perturbed_per_object", "random_per_object", "min_pixels",
                     "min_trials_per_object"):
            v = getattr(self, name)
            if int(v) != v or v < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {v}")
        for name in ("proposals_per_object", "max_trials_per_scene"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v}")
        if not 0.0 <= self.max_approach_tilt_deg < 90.0 or not 0.0 < self.friction_cone_deg < 90.0:
            raise ValueError("need 0 <= max_approach_tilt_deg < 90 and 0 < friction_cone_deg < 90")
        lo, hi = self.depth_range
        if not 0.0 <= lo <= hi:
            raise ValueError(f"depth_range must satisfy 0 <= low <= high, got {self.depth_range}")
        a, b = self.perturb_angle_deg
        if not 0.0 <= a <= b <= 90.0:
            raise ValueError(f"perturb_angle_deg must satisfy 0 <= low <= high <= 90, got {self.perturb_angle_deg}")
        if min(self.fingertip_clearance, self.side_clearance, self.open_margin, self.perturb_shift) < 0:
            raise ValueError("clearances, open_margin and perturb_shift must be >= 0")


@dataclass(frozen=True)
class GenerationParams:
    """Everything that determines the content of a data set (stored in the manifest, checked on resume)."""

    num_scenes: int
    views_per_scene: int = 4
    width: int = 640
    height: int = 480
    seed: int = 0
    shard_size: int = 16
    split: str = "train"
    source: str = "mixed"
    objects_dir: str | None = None
    save_rgb: bool = False
    jaw_size_m: float = DEFAULT_JAW_SIZE_M
    randomization: GraspSceneRandomization = field(default_factory=GraspSceneRandomization)
    candidates: CandidateParams = field(default_factory=CandidateParams)
    trial: TrialConfig = field(default_factory=TrialConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)

    def __post_init__(self) -> None:
        check_dataset_params(self)
        if not (math.isfinite(self.jaw_size_m) and self.jaw_size_m > 0):
            raise ValueError(f"jaw_size_m must be > 0, got {self.jaw_size_m}")

    @property
    def num_views(self) -> int:
        return self.num_scenes * self.views_per_scene

    @property
    def num_shards(self) -> int:
        return -(-self.num_views // self.shard_size)

    @property
    def scenes_per_shard(self) -> int:
        return self.shard_size // self.views_per_scene

    def shard_views(self, shard: int) -> int:
        """Number of views in shard ``shard``."""
        return min(self.shard_size, self.num_views - shard * self.shard_size)

    def intrinsics(self) -> CameraIntrinsics:
        """RealSense-D435-like pinhole scaled to the image size."""
        return CameraIntrinsics.realsense_d435(int(self.width), int(self.height))

    def identity(self) -> dict[str, Any]:
        """The parameters that must match for shards to be reused (all but num_scenes). Parameters added later
        are left out while at the value that gives the earlier behaviour, so the sets made before them resume."""
        return _without_neutral_later_params(asdict(self))


def _without_neutral_later_params(params: dict[str, Any]) -> dict[str, Any]:
    """``params`` (GenerationParams as a dict) less num_scenes and the later parameters at their neutral value."""
    d = dict(params)
    d.pop("num_scenes", None)
    d["candidates"] = {k: v for k, v in dict(d.get("candidates", {})).items()
                       if not (k in _LATER_CANDIDATE_PARAMS and v == _LATER_CANDIDATE_PARAMS[k])}
    return d


@dataclass
class ShardResult:
    """What one worker did for one shard: views written, object keys, counts (deterministic) and timing (s)."""

    shard: int
    num_views: int
    keys: list[str]
    stats: dict[str, Any]
    seconds: dict[str, float]
    skipped: bool = False


@dataclass
class GenerationReport:
    """What a generate() call did. Rates count the work of this call only (wall clock, all workers together)."""

    out_dir: Path
    num_views: int
    num_shards: int
    shards_written: int
    shards_skipped: int
    shards_left: int
    seconds: float
    views_written: int
    trials: int
    successes: int
    trials_per_second: float
    trial_seconds: float
    bytes_on_disk: int
    totals: dict[str, Any]


# ------------------------------------------------------------------------------------------------- candidates
@dataclass(frozen=True)
class Candidate:
    """A grasp to try: world TCP pose (position m, quaternion xyzw; grasp-frame convention), pre-grasp opening (m),
    the target's body id and scene label, the kind (index into CANDIDATE_KINDS) and the contact width the rays
    measured (m, NaN when the jaws' line does not hit the object from outside on both sides)."""

    position: np.ndarray
    quaternion: np.ndarray
    opening: float
    body_id: int
    label: int
    kind: int
    contact_width: float


def scene_rng(seed: int, scene_index: int) -> np.random.Generator:
    """The random stream of one scene (independent of which worker renders it)."""
    return np.random.default_rng([int(seed), int(scene_index), _SCENE_SALT])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def approach_directions(rng: np.random.Generator, n: int, max_tilt_deg: float) -> np.ndarray:
    """(n, 3) unit approach vectors (pointing down, world frame), uniform over the cap within ``max_tilt_deg`` of
    straight down."""
    cos_max = math.cos(math.radians(max_tilt_deg))
    cos_t = rng.uniform(cos_max, 1.0, size=n)
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t ** 2))
    az = rng.uniform(-math.pi, math.pi, size=n)
    return np.stack([sin_t * np.cos(az), sin_t * np.sin(az), -cos_t], axis=1)


def perpendicular_basis(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two (n, 3) unit vectors e1, e2 with (e1, e2, a) right-handed and orthonormal, for (n, 3) unit vectors a."""
    helper = np.where(np.abs(a[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    e1 = _unit(np.cross(helper, a))
    e2 = np.cross(a, e1)
    return e1, e2


def grasp_quaternion(approach: np.ndarray, closing: np.ndarray) -> np.ndarray:
    """Quaternion (xyzw) of the grasp frame with +z = approach and +y = closing (made perpendicular to it)."""
    z = _unit(np.asarray(approach, float))
    y = _unit(np.asarray(closing, float) - (np.asarray(closing, float) @ z) * z)
    return matrix_to_quaternion(np.column_stack([np.cross(y, z), y, z]))


_RAY_GROUP = 0x4000  # collision filter group given to the one body that targeted ray casts may hit


def _cast(client: int, starts: np.ndarray, ends: np.ndarray, only_body: int | None = None) -> tuple[np.ndarray, ...]:
    """Ray casts: (body ids, hit fractions, hit points (n, 3), hit normals (n, 3)); body -1 = no hit.

    ``only_body``: the rays see that body alone (its collision filter group is switched to a group of its own for
    the casts, then back to pybullet's default for dynamic bodies: group 1, mask all).
    """
    import pybullet as p

    if len(starts) == 0:
        z = np.zeros((0, 3))
        return np.zeros(0, int), np.zeros(0), z, z
    mask = -1
    links: list[int] = []
    if only_body is not None:
        links = list(range(-1, p.getNumJoints(only_body, physicsClientId=client)))
        for link in links:
            p.setCollisionFilterGroupMask(only_body, link, _RAY_GROUP, -1, physicsClientId=client)
        mask = _RAY_GROUP
    try:
        res = []
        for k in range(0, len(starts), p.MAX_RAY_INTERSECTION_BATCH_SIZE - 1):
            res += p.rayTestBatch(starts[k:k + p.MAX_RAY_INTERSECTION_BATCH_SIZE - 1].tolist(),
                                  ends[k:k + p.MAX_RAY_INTERSECTION_BATCH_SIZE - 1].tolist(), numThreads=1,
                                  collisionFilterMask=mask, physicsClientId=client)
    finally:
        for link in links:
            p.setCollisionFilterGroupMask(only_body, link, 1, -1, physicsClientId=client)
    ids = np.array([r[0] for r in res], dtype=int)
    frac = np.array([r[2] for r in res], dtype=float)
    pos = np.array([r[3] for r in res], dtype=float).reshape(-1, 3)
    nrm = np.array([r[4] for r in res], dtype=float).reshape(-1, 3)
    return ids, frac, pos, nrm


# Where the jaws are probed, relative to the TCP: levels along the approach (m; + = deeper, from the pad tips up to
# just below the palm, which is 0.037 m behind the TCP) and lateral offsets along the grasp x axis (the fingers are
# about 2 cm wide).
JAW_LEVELS = tuple(np.round(np.linspace(FINGERTIP_BEYOND_TCP, -0.035, 11), 5).tolist())
JAW_LATERALS = (-0.008, 0.0, 0.008)


@dataclass
class _Jaws:
    """What the closing jaws would meet, per candidate.

    valid: both rays along the TCP line hit the body from outside; ext1 / ext2 (m): how far the body reaches from the
    TCP line towards -closing / +closing over the whole finger area; width = ext1 + ext2 (NaN when not valid);
    shift (m): move the TCP this far along the closing axis to centre it between them; cos1 / cos2: cosine between
    the surface normal at the outermost contact and -closing / +closing.
    """

    valid: np.ndarray
    width: np.ndarray
    shift: np.ndarray
    cos1: np.ndarray
    cos2: np.ndarray
    ext1: np.ndarray
    ext2: np.ndarray


def measure_jaws(client: int, body: int, centres: np.ndarray, approach: np.ndarray, closing: np.ndarray,
                 reach: float) -> _Jaws:
    """Cast rays that see only ``body`` towards each TCP line from -/+ ``reach`` (m; start outside the body) along the
    closing axis, at the JAW_LEVELS x JAW_LATERALS points of the finger area; the first hits are where each jaw would
    stop on the body. Other bodies in the way are ignored (the physical trial meets them)."""
    n = len(centres)
    levels = np.asarray(JAW_LEVELS)
    lats = np.asarray(JAW_LATERALS)
    lateral = np.cross(closing, approach)  # the grasp x axis
    q = (centres[:, None, None, :] + levels[None, :, None, None] * approach[:, None, None, :]
         + lats[None, None, :, None] * lateral[:, None, None, :])  # (n, L, O, 3)
    d = np.broadcast_to(closing[:, None, None, :], q.shape)
    ends = q.reshape(-1, 3)
    starts = np.concatenate([(q - reach * d).reshape(-1, 3), (q + reach * d).reshape(-1, 3)])
    ids, frac, pos, nrm = _cast(client, starts, np.concatenate([ends, ends]), only_body=body)
    shape = q.shape[:3]
    m = int(np.prod(shape))
    hit = (ids == body) & (frac > 1e-3)  # a ray that starts inside the object reports fraction 0 (or nothing)
    h1, h2 = hit[:m].reshape(shape), hit[m:].reshape(shape)
    e1 = np.einsum("nloi,nloi->nlo", q - pos[:m].reshape(q.shape), d)  # distance of the -closing surface
    e2 = np.einsum("nloi,nloi->nlo", pos[m:].reshape(q.shape) - q, d)
    e1 = np.where(h1, e1, -np.inf).reshape(n, -1)
    e2 = np.where(h2, e2, -np.inf).reshape(n, -1)
    centre_index = int(np.argmin(np.abs(levels))) * len(lats) + int(np.argmin(np.abs(lats)))
    valid = h1.reshape(n, -1)[:, centre_index] & h2.reshape(n, -1)[:, centre_index]
    k1, k2 = np.argmax(e1, axis=1), np.argmax(e2, axis=1)
    ext1 = e1[np.arange(n), k1]
    ext2 = e2[np.arange(n), k2]
    width = np.where(valid, ext1 + ext2, np.nan)
    shift = np.where(valid, (ext2 - ext1) / 2.0, 0.0)
    n1 = _unit(nrm[:m].reshape(n, -1, 3)[np.arange(n), k1])
    n2 = _unit(nrm[m:].reshape(n, -1, 3)[np.arange(n), k2])
    cos1 = np.einsum("ij,ij->i", n1, -closing)
    cos2 = np.einsum("ij,ij->i", n2, closing)
    return _Jaws(valid, width, shift, cos1, cos2, np.where(valid, ext1, np.nan), np.where(valid, ext2, np.nan))


def raise_above_table(position: np.ndarray, quaternion: np.ndarray, opening: float, clearance: float
                      ) -> np.ndarray:
    """The TCP moved back along the approach just enough that the lowest corner of the open fingertips (grasp
    frame x = +-FINGER_HALF_WIDTH, y = +-(opening / 2 .. opening / 2 + FINGERTIP_THICKNESS), z =
    FINGERTIP_BEYOND_TCP) is ``clearance`` above the table top (z = 0); unchanged when it already is."""
    from graspseg_ros.camera_model import quaternion_to_matrix

    R = quaternion_to_matrix(quaternion)
    half = opening / 2.0
    corners = np.array([[sx * FINGER_HALF_WIDTH, sy * y, FINGERTIP_BEYOND_TCP]
                        for sx in (-1.0, 1.0) for sy in (-1.0, 1.0) for y in (half, half + FINGERTIP_THICKNESS)])
    lowest = float(position[2] + np.min(corners @ R[2, :]))
    lift = clearance - lowest
    if lift <= 0:
        return np.asarray(position, dtype=float)
    approach = R[:, 2]
    return np.asarray(position, dtype=float) - approach * lift / max(-approach[2], 1e-3)


def object_candidates(client: int, body: int, label: int, rng: np.random.Generator, params: CandidateParams,
                      max_opening: float) -> list[Candidate]:
    """Antipodal, perturbed and random candidates for one object (see the module docstring), in that order."""
    from sim_bridge.objects import body_aabb

    m = params.proposals_per_object
    lo, hi = body_aabb(client, body)
    # every random draw happens whatever the ray casts return, so the stream stays aligned
    xy = lo[:2] + (0.15 + 0.7 * rng.uniform(size=(m, 2))) * (hi[:2] - lo[:2])
    approach = approach_directions(rng, m, params.max_approach_tilt_deg)
    depth = rng.uniform(*params.depth_range, size=m)
    psi = rng.uniform(0.0, math.pi, size=m)
    turn = np.radians(rng.uniform(*params.perturb_angle_deg, size=m)) * rng.choice([-1.0, 1.0], size=m)
    shift = rng.uniform(0.0, 1.0, size=m) * params.perturb_shift
    shift_dir = rng.uniform(-math.pi, math.pi, size=m)

    top = np.column_stack([xy, np.full(m, hi[2] + 0.005)])
    down = (hi[2] - lo[2] + 0.05) / np.maximum(-approach[:, 2], 0.5)
    ids, _, surface, _ = _cast(client, top - 0.25 * approach, top + down[:, None] * approach)
    on_object = np.flatnonzero(ids == body)
    if len(on_object) == 0:
        return []
    # TCP below the surface point, pad tips kept above the table
    max_depth = (surface[:, 2] - params.fingertip_clearance) / np.maximum(-approach[:, 2], 1e-3) - FINGERTIP_BEYOND_TCP
    depth = np.clip(np.minimum(depth, max_depth), 0.002, None)
    e1, e2 = perpendicular_basis(approach)
    closing = np.cos(psi)[:, None] * e1 + np.sin(psi)[:, None] * e2
    centres = surface + depth[:, None] * approach
    reach = float(np.linalg.norm(hi - lo)) + 0.02  # every ray starts outside the object
    sel = on_object
    jaws = measure_jaws(client, body, centres[sel], approach[sel], closing[sel], reach)
    cone = math.cos(math.radians(params.friction_cone_deg))
    good = (jaws.valid & (jaws.width <= max_opening - 2.0 * params.side_clearance)
            & (jaws.cos1 >= cone) & (jaws.cos2 >= cone))

    def opening_of(j: _Jaws, centred: bool) -> np.ndarray:
        """Contact width + margin for a centred TCP, else twice the larger reach + margin; capped; the maximum when
        the jaws' line misses the object."""
        need = j.width if centred else 2.0 * np.fmax(j.ext1, j.ext2)
        return np.where(np.isfinite(need), np.minimum(max_opening, np.nan_to_num(need) + params.open_margin),
                        max_opening)

    out: list[Candidate] = []

    def add(position: np.ndarray, a: np.ndarray, d: np.ndarray, opening: float, kind: int, width: float) -> None:
        quat = grasp_quaternion(a, d)
        position = raise_above_table(position, quat, opening, params.fingertip_clearance)
        out.append(Candidate(position, quat, float(opening), body, label, kind, float(width)))

    chosen = np.flatnonzero(good)[:params.antipodal_per_object]  # indices into sel
    tcp = centres[sel] + jaws.shift[:, None] * closing[sel]
    openings = opening_of(jaws, centred=True)
    for j in chosen:
        i = sel[j]
        add(tcp[j], approach[i], closing[i], openings[j], ANTIPODAL, jaws.width[j])
    parents = chosen[:params.perturbed_per_object]
    if len(parents):
        idx = sel[parents]
        c, s = np.cos(turn[idx])[:, None], np.sin(turn[idx])[:, None]
        a, d = approach[idx], closing[idx]
        new_closing = c * d + s * np.cross(a, d)
        f1, f2 = perpendicular_basis(a)
        offset = shift[idx, None] * (np.cos(shift_dir[idx])[:, None] * f1 + np.sin(shift_dir[idx])[:, None] * f2)
        new_centres = tcp[parents] + offset
        pj = measure_jaws(client, body, new_centres, a, new_closing, reach)
        p_open = opening_of(pj, centred=False)
        for k in range(len(parents)):
            add(new_centres[k], a[k], new_closing[k], p_open[k], PERTURBED, pj.width[k])
    used = set(chosen.tolist())
    n_random = max(params.random_per_object, params.min_trials_per_object - len(chosen) - len(parents))
    rest = [j for j in range(len(sel)) if j not in used][:n_random]
    openings = opening_of(jaws, centred=False)
    for j in rest:
        i = sel[j]
        add(centres[i], approach[i], closing[i], openings[j], RANDOM, jaws.width[j])
    return out


# ------------------------------------------------------------------------------------------------- one worker
@dataclass
class _Trial:
    candidate: Candidate
    success: bool
    outcome: int


class GraspLabeler:
    """Builds scenes, renders them, tries grasps and writes shards, in one pybullet DIRECT client (one per process)."""

    def __init__(self, params: GenerationParams) -> None:
        import pybullet as p

        from sim_bridge.objects import ObjectCatalog

        self.params = params
        self.client = p.connect(p.DIRECT)
        if self.client < 0:
            raise RuntimeError("pybullet could not connect in DIRECT mode")
        self.catalog = ObjectCatalog.from_source(params.source, params.split, params.objects_dir)
        self.intrinsics = params.intrinsics()
        self.camera_rnd = params.randomization.camera_randomization()
        self.seconds = {"scene": 0.0, "render": 0.0, "candidates": 0.0, "trials": 0.0}
        self._scene_log = logging.getLogger("sim_bridge.scene")
        self._scene_log_level = self._scene_log.level
        self._scene_log.setLevel(logging.ERROR)

    def close(self) -> None:
        import pybullet as p

        if self.client >= 0:
            p.disconnect(self.client)
            self.client = -1
            self._scene_log.setLevel(self._scene_log_level)

    def _build_scene(self, rng: np.random.Generator) -> tuple[Any, list[Any], dict[str, Any]]:
        from sim_bridge.objects import ObjectCatalog
        from sim_bridge.scene import SceneConfig, TableConfig, populate_scene_detailed, reset_world

        rnd = self.params.randomization
        table = TableConfig()
        scale = rng.uniform(*rnd.object_scale)
        catalog = ObjectCatalog(tuple(replace(s, scale=s.scale * scale) for s in self.catalog.specs))
        num = int(rng.integers(rnd.num_objects[0], rnd.num_objects[1] + 1))
        scene_type = "pile" if rng.uniform() < rnd.pile_probability else "packed"
        half = np.array([rng.uniform(*rnd.spawn_half_extent), rng.uniform(*rnd.spawn_half_extent)])
        room = np.maximum(np.array([table.size_x, table.size_y]) / 2.0 - half - 0.1, 0.0)
        room = np.minimum(room, 0.1)  # stay near the table centre (the camera looks at the objects anyway)
        spawn = np.asarray(table.center_xy) + rng.uniform(-1.0, 1.0, size=2) * room
        drop = rng.uniform(*rnd.drop_height)
        for attempt in range(MAX_SCENE_TRIES):
            world = reset_world(self.client, table)
            config = SceneConfig(scene_type=scene_type, num_objects=num, seed=int(rng.integers(2 ** 31)),
                                 source=self.params.source, split=self.params.split,
                                 objects_dir=self.params.objects_dir,
                                 spawn_center_xy=(float(spawn[0]), float(spawn[1])),
                                 spawn_half_extents=(float(half[0]), float(half[1])), drop_height=float(drop),
                                 settle_time=rnd.settle_time)
            result = populate_scene_detailed(self.client, config, table, catalog)
            if result.objects:
                break
        meta = {"scene_type": scene_type, "num_requested": num, "num_placed": len(result.objects),
                "num_dropped": len(result.dropped), "object_scale": float(scale), "layout_attempts": attempt + 1}
        return world, result.objects, meta

    def _render_views(self, rng: np.random.Generator, world: Any, objects: list[Any]) -> list[dict[str, Any]]:
        import pybullet as p

        from sim_bridge.objects import body_aabb
        from sim_bridge.rendering import render
        from sim_bridge.datasets.uois import sample_camera

        params = self.params
        body_to_label = {o.body_id: o.label for o in objects}
        centres = np.array([np.mean(body_aabb(self.client, o.body_id), axis=0) for o in objects]).reshape(-1, 3)
        min_pixels = self._min_pixels()
        views = []
        for _ in range(params.views_per_scene):
            for attempt in range(MAX_VIEW_TRIES):
                position, quat, cam_info = sample_camera(rng, centres, np.array([0.5, 0.0, 0.0]), self.camera_rnd)
                cap = render(self.client, self.intrinsics, position, quat, body_to_label,
                             renderer=p.ER_TINY_RENDERER)
                valid = np.isfinite(cap.depth)
                instances = np.where(valid, cap.instances, 0)
                counts = np.bincount(instances.ravel().astype(np.int64), minlength=len(objects) + 1)
                if not objects or counts[1:].max() >= min_pixels:
                    break
            views.append({"capture": cap, "instances": instances, "counts": counts,
                          "semantic": sd.semantic_labels(cap.body_ids, cap.depth, instances, world.table_id),
                          "camera": dict(cam_info, attempts=attempt + 1)})
        return views

    def _min_pixels(self) -> int:
        c = self.params.candidates
        return c.min_pixels if c.min_pixels > 0 else max(20, int(5e-4 * self.params.width * self.params.height))

    def _candidates(self, rng: np.random.Generator, objects: list[Any], views: list[dict[str, Any]]
                    ) -> list[Candidate]:
        cand = self.params.candidates
        min_pixels = self._min_pixels()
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

    def _run_trials(self, candidates: list[Candidate]) -> list[_Trial]:
        from sim_bridge.floating_gripper import GraspTester

        tester = GraspTester(self.client, self.params.trial, self.params.gripper)
        try:
            trials = []
            for c in candidates:
                r = tester.test(c.position, c.quaternion, c.opening, c.body_id)
                trials.append(_Trial(c, r.success, r.outcome_index))
            return trials
        finally:
            tester.close()

    def _view_labels(self, trials: list[_Trial], view: dict[str, Any]) -> GraspLabels:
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

        from sim_bridge.objects import split_of

        params = self.params
        rng = scene_rng(params.seed, scene_index)
        t0 = time.perf_counter()
        world, objects, meta = self._build_scene(rng)
        if params.split != "all":
            wrong = [o.spec.key for o in objects if split_of(o.spec.key) != params.split]
            if wrong:
                raise RuntimeError(f"objects outside split {params.split!r} were placed: {wrong}")
        t1 = time.perf_counter()
        views = self._render_views(rng, world, objects)
        t2 = time.perf_counter()
        candidates = self._candidates(rng, objects, views)
        t3 = time.perf_counter()
        trials = self._run_trials(candidates)
        t4 = time.perf_counter()
        for key, dt in (("scene", t1 - t0), ("render", t2 - t1), ("candidates", t3 - t2), ("trials", t4 - t3)):
            self.seconds[key] += dt
        keys = np.array([o.spec.key for o in objects], dtype=str)
        poses = np.array([np.concatenate(p.getBasePositionAndOrientation(o.body_id, physicsClientId=self.client))
                          for o in objects], dtype=np.float64).reshape(-1, 7)
        out = []
        for view_id, view in enumerate(views):
            cap = view["capture"]
            labels = self._view_labels(trials, view)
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
                "meta": np.array(json.dumps(_rounded(view_meta), sort_keys=True)),
            }
            if params.save_rgb:
                arrays["rgb"] = cap.rgb
            arrays.update(labels.to_arrays())
            out.append(arrays)
        stats = _trial_stats(trials)
        stats["scenes"] = 1
        stats["objects"] = len(objects)
        stats["view_labels"] = int(sum(len(v["grasp_labels"]) for v in out))
        stats["view_successes"] = int(sum(int(v["grasp_success"].sum()) for v in out))
        return out, stats

    def make_shard(self, shard: int, out_dir: Path) -> ShardResult:
        """Label shard ``shard`` and write it atomically."""
        params = self.params
        n = params.shard_views(shard)
        first_scene = shard * params.shard_size // params.views_per_scene
        before = dict(self.seconds)
        views: list[dict[str, np.ndarray]] = []
        scene_ids: list[int] = []
        view_ids: list[int] = []
        stats: dict[str, Any] = {}
        for s in range(first_scene, first_scene + n // params.views_per_scene):
            scene_views, scene_stats = self.label_scene(s)
            stats = _merge_stats(stats, scene_stats)
            for v, arrays in enumerate(scene_views):
                views.append(arrays)
                scene_ids.append(s)
                view_ids.append(v)
        intr = self.intrinsics
        row = [intr.fx, intr.fy, intr.cx, intr.cy, float(intr.width), float(intr.height)]
        used = sorted({str(k) for arrays in views for k in arrays["object_keys"]})
        stats["views"] = len(views)
        members: dict[str, np.ndarray] = {
            "format_version": np.array(sd.FORMAT_VERSION, dtype=np.int64),
            "grasp_format_version": np.array(GRASP_FORMAT_VERSION, dtype=np.int64),
            "num_views": np.array(len(views), dtype=np.int64),
            "depth_unit_m": np.array(sd.DEPTH_UNIT_M, dtype=np.float64),
            "intrinsics": np.array([row] * len(views), dtype=np.float64).reshape(-1, 6),
            "scene_ids": np.array(scene_ids, dtype=np.int64),
            "view_ids": np.array(view_ids, dtype=np.int64),
            "shard_keys": np.array(used, dtype=str),
            "shard_stats": np.array(json.dumps(stats, sort_keys=True)),
        }
        for i, arrays in enumerate(views):
            for name, value in arrays.items():
                members[f"{name}_{i:04d}"] = value
        sd.write_npz_atomic(out_dir / sd.shard_name(shard), members)
        seconds = {k: self.seconds[k] - before[k] for k in self.seconds}
        return ShardResult(shard, len(views), used, stats, seconds)


def _trial_stats(trials: Sequence[_Trial]) -> dict[str, Any]:
    by_kind = {k: [0, 0] for k in CANDIDATE_KINDS}
    by_outcome = {k: 0 for k in OUTCOMES}
    for t in trials:
        by_kind[CANDIDATE_KINDS[t.candidate.kind]][0] += 1
        by_kind[CANDIDATE_KINDS[t.candidate.kind]][1] += int(t.success)
        by_outcome[OUTCOMES[t.outcome]] += 1
    return {"trials": len(trials), "successes": int(sum(t.success for t in trials)),
            "by_kind": {k: {"trials": v[0], "successes": v[1]} for k, v in by_kind.items()},
            "by_outcome": by_outcome}


def _merge_stats(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """Sum two count dictionaries (nested dictionaries key by key)."""
    out = dict(a)
    for k, v in b.items():
        if isinstance(v, dict):
            out[k] = _merge_stats(out.get(k, {}), v)
        else:
            out[k] = out.get(k, 0) + v
    return out


def _rounded(value: Any, digits: int = 6) -> Any:
    if isinstance(value, float):
        return round(value, digits)
    if isinstance(value, dict):
        return {k: _rounded(v, digits) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_rounded(v, digits) for v in value]
    return value


# Per-process state of the pool workers.
_WORKER: GraspLabeler | None = None


def _worker_init(params: GenerationParams) -> None:
    global _WORKER
    _WORKER = GraspLabeler(params)


def _worker_shard(task: tuple[int, str, float | None]) -> ShardResult:
    shard, out_dir, deadline = task
    assert _WORKER is not None, "worker not initialised"
    if deadline is not None and time.time() >= deadline:
        return ShardResult(shard, 0, [], {}, {}, skipped=True)
    return _WORKER.make_shard(shard, Path(out_dir))


# ------------------------------------------------------------------------------------------------- driver
def _existing_shard(path: Path, expected_views: int) -> tuple[list[str], dict[str, Any]] | None:
    """(object keys, counts) of a finished shard with the expected number of views, else None."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as npz:
            if (sd.shard_num_views(npz) != expected_views or int(npz["format_version"]) != sd.FORMAT_VERSION
                    or int(npz["grasp_format_version"]) != GRASP_FORMAT_VERSION):
                return None
            return [str(k) for k in npz["shard_keys"]], json.loads(str(npz["shard_stats"]))
    except Exception as exc:  # a damaged file is labelled again
        LOG.warning("shard %s is unreadable (%s); labelling it again", path, exc)
        return None


def _check_manifest(out_dir: Path, params: GenerationParams) -> list[dict[str, Any]]:
    """Raise if ``out_dir`` holds a data set of other parameters; returns the earlier runs' timing records."""
    manifest = out_dir / sd.MANIFEST_NAME
    if not manifest.is_file():
        return []
    info = json.loads(manifest.read_text())
    if info.get("generator") != "sim_bridge.datasets.grasp_labels":
        raise ValueError(f"{out_dir} holds a data set of another generator ({info.get('generator')})")
    old = _without_neutral_later_params(info.get("params", {}))
    new = json.loads(json.dumps(params.identity()))
    if old != new:
        diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        raise ValueError(f"{out_dir} holds a data set made with other parameters ({', '.join(diff)}); "
                         "use another folder or resume=False")
    return list(info.get("runs", []))


def _write_manifest(out_dir: Path, params: GenerationParams, done: dict[int, tuple[list[str], dict[str, Any]]],
                    complete: bool, runs: list[dict[str, Any]]) -> dict[str, Any]:
    from sim_bridge.objects import split_of

    keys = sorted({k for ks, _ in done.values() for k in ks})
    totals: dict[str, Any] = {}
    for _, stats in done.values():
        totals = _merge_stats(totals, stats)
    intr = params.intrinsics()
    info = {
        "generator": "sim_bridge.datasets.grasp_labels", "generator_version": GENERATOR_VERSION,
        "format_version": sd.FORMAT_VERSION, "grasp_format_version": GRASP_FORMAT_VERSION, "complete": complete,
        "params": json.loads(json.dumps(asdict(params))),
        "num_scenes": params.num_scenes, "num_views": params.num_views, "num_shards": params.num_shards,
        "intrinsics": {"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy, "width": intr.width,
                       "height": intr.height},
        "depth_unit_m": sd.DEPTH_UNIT_M,
        "classes": {"background": sd.BACKGROUND, "table": sd.TABLE, "object": sd.OBJECT},
        "outcomes": list(OUTCOMES), "candidate_kinds": list(CANDIDATE_KINDS),
        "totals": totals,
        "objects": {"split": params.split, "source": params.source, "num_used": len(keys),
                    "splits_of_used": sorted({split_of(k) for k in keys}), "keys": keys},
        "shards": [{"file": sd.shard_name(k), "num_views": params.shard_views(k)} for k in sorted(done)],
        "runs": runs,
    }
    tmp = out_dir / f"{sd.MANIFEST_NAME}.tmp{os.getpid()}"
    tmp.write_text(json.dumps(info, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, out_dir / sd.MANIFEST_NAME)
    return info


def _run_shards(params: GenerationParams, out_dir: Path, todo: list[int], workers: int, deadline: float | None
                ) -> Iterator[ShardResult]:
    """Label the shards in ``todo``: in this process for one worker, else in a spawn-started Pool."""
    if workers <= 1 or len(todo) <= 1:
        labeler = GraspLabeler(params)
        try:
            for shard in todo:
                if deadline is not None and time.time() >= deadline:
                    yield ShardResult(shard, 0, [], {}, {}, skipped=True)
                    continue
                yield labeler.make_shard(shard, out_dir)
        finally:
            labeler.close()
        return
    with spawn_pool(min(workers, len(todo)), _worker_init, (params,)) as pool:
        yield from pool.imap_unordered(_worker_shard, [(k, str(out_dir), deadline) for k in todo], chunksize=1)


def generate(out_dir: str | Path, num_scenes: int, views_per_scene: int = 4, width: int = 640, height: int = 480,
             seed: int = 0, workers: int = 2, shard_size: int = 16, split: str = "train", resume: bool = True,
             source: str = "mixed", objects_dir: str | None = None, save_rgb: bool = False,
             randomization: GraspSceneRandomization = GraspSceneRandomization(),
             candidates: CandidateParams = CandidateParams(), trial: TrialConfig = TrialConfig(),
             gripper: GripperConfig = GripperConfig(), jaw_size_m: float = DEFAULT_JAW_SIZE_M,
             max_minutes: float | None = None, progress: bool = True) -> GenerationReport:
    """Label ``num_scenes`` x ``views_per_scene`` views into ``out_dir`` (shards + manifest.json).

    ``resume`` keeps finished shards (the manifest's other parameters must match, else ValueError); ``workers``
    processes label shards in parallel, each with its own pybullet client. ``max_minutes``: no shard is started
    after that much wall time (the ones running finish); the manifest then lists the finished shards and says
    ``complete: false``, and a later call with resume completes the set. ``progress`` shows a tqdm bar over views.
    """
    params = GenerationParams(num_scenes=int(num_scenes), views_per_scene=int(views_per_scene), width=int(width),
                              height=int(height), seed=int(seed), shard_size=int(shard_size), split=split,
                              source=source, objects_dir=None if objects_dir is None else str(objects_dir),
                              save_rgb=bool(save_rgb), jaw_size_m=float(jaw_size_m), randomization=randomization,
                              candidates=candidates, trial=trial, gripper=gripper)
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers}")
    if max_minutes is not None and not max_minutes > 0:
        raise ValueError(f"max_minutes must be > 0, got {max_minutes}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob(f"{sd.SHARD_PREFIX}*.npz.tmp*"):
        stale.unlink()
    runs = _check_manifest(out, params) if resume else []
    done: dict[int, tuple[list[str], dict[str, Any]]] = {}
    if resume:
        for k in range(params.num_shards):
            found = _existing_shard(out / sd.shard_name(k), params.shard_views(k))
            if found is not None:
                done[k] = found
    todo = [k for k in range(params.num_shards) if k not in done]
    _write_manifest(out, params, done, complete=not todo, runs=runs)
    skipped = params.num_shards - len(todo)
    started = time.perf_counter()
    deadline = None if max_minutes is None else time.time() + 60.0 * float(max_minutes)
    written, left, views_written, trials, successes = 0, 0, 0, 0, 0
    trial_seconds = 0.0
    from tqdm import tqdm

    with tqdm(total=params.num_views, initial=sum(params.shard_views(k) for k in done), unit="view",
              disable=not progress, desc=f"grasps {params.split}", dynamic_ncols=True) as bar:
        for res in _run_shards(params, out, todo, int(workers), deadline):
            if res.skipped:
                left += 1
                continue
            done[res.shard] = (res.keys, res.stats)
            written += 1
            views_written += res.num_views
            trials += int(res.stats.get("trials", 0))
            successes += int(res.stats.get("successes", 0))
            trial_seconds += float(res.seconds.get("trials", 0.0))
            bar.update(res.num_views)
            bar.set_postfix(trials=trials, success=f"{successes / max(trials, 1):.2f}")
    seconds = time.perf_counter() - started
    if written:
        runs.append({"workers": int(workers), "shards": written, "views": views_written, "trials": trials,
                     "successes": successes, "seconds": round(seconds, 1),
                     "trials_per_hour": round(3600.0 * trials / seconds) if seconds > 0 else 0,
                     "trial_seconds_per_trial": round(trial_seconds / trials, 4) if trials else None})
    info = _write_manifest(out, params, done, complete=len(done) == params.num_shards, runs=runs)
    size = sum((out / sd.shard_name(k)).stat().st_size for k in done)
    return GenerationReport(out_dir=out, num_views=params.num_views, num_shards=params.num_shards,
                            shards_written=written, shards_skipped=skipped, shards_left=left, seconds=seconds,
                            views_written=views_written, trials=trials, successes=successes,
                            trials_per_second=trials / seconds if trials and seconds > 0 else 0.0,
                            trial_seconds=trial_seconds, bytes_on_disk=size, totals=info["totals"])


# ------------------------------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="graspseg-gen-grasps", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="output folder (shards + manifest.json)")
    ap.add_argument("--scenes", type=int, required=True, help="number of scenes")
    ap.add_argument("--views", type=int, default=4, help="camera views per scene (default 4)")
    ap.add_argument("--size", type=parse_size, default=(640, 480), help="image WIDTHxHEIGHT (default 640x480)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--shard-size", type=int, default=16, help="views per shard (multiple of --views; default 16)")
    ap.add_argument("--split", choices=SPLIT_CHOICES, default="train", help="object split (default train)")
    ap.add_argument("--source", choices=SOURCE_CHOICES, default="mixed", help="object source (default mixed)")
    ap.add_argument("--objects-dir", default=None, help="folder of URDFs (only with --source dir)")
    ap.add_argument("--min-objects", type=int, default=1)
    ap.add_argument("--max-objects", type=int, default=15)
    ap.add_argument("--antipodal", type=int, default=6, help="antipodal candidates per object (default 6)")
    ap.add_argument("--perturbed", type=int, default=2, help="perturbed candidates per object (default 2)")
    ap.add_argument("--random", type=int, default=2, help="random candidates per object (default 2)")
    ap.add_argument("--min-trials-per-object", type=int, default=0,
                    help="top an object's candidates up to this many with random ones (default 0: no top-up)")
    ap.add_argument("--max-trials-per-scene", type=int, default=120)
    ap.add_argument("--proposals", type=int, default=CandidateParams.proposals_per_object,
                    help="surface points / directions drawn per object, the antipodal candidates are picked from "
                         "them (default %(default)s)")
    ap.add_argument("--max-minutes", type=float, default=None, help="start no shard after this many minutes")
    ap.add_argument("--rgb", action="store_true", help="also store the RGB images")
    ap.add_argument("--no-resume", action="store_true", help="label every shard again")
    ap.add_argument("--no-progress", action="store_true")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    exit_on_sigterm()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        rnd = GraspSceneRandomization(num_objects=(args.min_objects, args.max_objects))
        cand = CandidateParams(antipodal_per_object=args.antipodal, perturbed_per_object=args.perturbed,
                               random_per_object=args.random, max_trials_per_scene=args.max_trials_per_scene,
                               proposals_per_object=args.proposals,
                               min_trials_per_object=args.min_trials_per_object)
        report = generate(args.out, args.scenes, views_per_scene=args.views, width=args.size[0],
                          height=args.size[1], seed=args.seed, workers=args.workers, shard_size=args.shard_size,
                          split=args.split, resume=not args.no_resume, source=args.source,
                          objects_dir=args.objects_dir, save_rgb=args.rgb, randomization=rnd, candidates=cand,
                          max_minutes=args.max_minutes, progress=not args.no_progress)
    except ValueError as exc:
        print(f"graspseg-gen-grasps: error: {exc}", file=sys.stderr)
        return 2
    totals = report.totals
    print(json.dumps({"out": str(report.out_dir), "views": report.num_views, "shards": report.num_shards,
                      "shards_written": report.shards_written, "shards_skipped": report.shards_skipped,
                      "shards_left": report.shards_left, "seconds": round(report.seconds, 1),
                      "trials": report.trials, "successes": report.successes,
                      "trials_per_hour": round(3600.0 * report.trials_per_second),
                      "total_trials": totals.get("trials", 0), "total_successes": totals.get("successes", 0),
                      "total_views": totals.get("views", 0), "megabytes": round(report.bytes_on_disk / 1e6, 1)}))
    return 0


if __name__ == "__main__":
    # Re-import under the package name so that pool workers (spawn) unpickle sim_bridge.datasets.grasp_labels, not __main__.
    from sim_bridge.datasets import grasp_labels as _module

    raise SystemExit(_module.main())
