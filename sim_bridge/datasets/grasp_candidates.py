"""Grasp candidates for one object from the scene geometry (pybullet ray casts that see only that object).

*antipodal*: an approach within ``max_approach_tilt_deg`` of straight down, a point on the object's top surface, the
TCP ``depth_range`` below it, a random closing direction; rays along the closing axis over the finger area
(JAW_LEVELS x JAW_LATERALS) find how far the object reaches towards each jaw; kept when both rays on the TCP line hit
it, it fits the open hand with ``side_clearance`` and the surface normals at the outermost contacts lie within
``friction_cone_deg`` of the closing axis; the TCP is centred between the contacts. *perturbed*: an antipodal one
turned about the approach and shifted sideways (near misses). *random*: no test. Every TCP is raised until the open
fingertips clear the table. `CandidateParams` (sim_bridge.datasets.grasp_params) holds the numbers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from graspseg_ros.camera_model import matrix_to_quaternion
from graspseg_ros.grasping.grasp_maps import CANDIDATE_KINDS
from graspseg_ros.gripper import PANDA_HAND
from sim_bridge.datasets.grasp_params import CandidateParams

ANTIPODAL, PERTURBED, RANDOM = range(len(CANDIDATE_KINDS))
FINGERTIP_BEYOND_TCP = PANDA_HAND.tip_beyond_tcp_m  # m: the pad tips reach this far past the TCP along the approach
FINGER_HALF_WIDTH = 0.0105  # m: half the fingers' extent along the grasp x axis
FINGERTIP_THICKNESS = 0.0143  # m: the tip's extent behind the pad face (along the closing axis)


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
