"""Closed triangle meshes in numpy: the solids the household objects are made of, and their checks and mass properties.

A :class:`Mesh` is one or more closed shells (every edge shared by exactly two triangles, counter-clockwise seen from
outside). Parts of an object are combined by concatenating their shells (:func:`combine`): overlapping shells are
not merged, so the mass properties of a union count the overlap of its parts twice (the joints are small).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components


@dataclass(frozen=True)
class Mesh:
    """vertices (N, 3) float64 in metres; faces (M, 3) int64 vertex indices, counter-clockwise seen from outside."""

    vertices: np.ndarray
    faces: np.ndarray

    def __post_init__(self) -> None:
        v, f = np.asarray(self.vertices), np.asarray(self.faces)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"a mesh needs (N, 3) vertices and (M, 3) faces, got {v.shape} and {f.shape}")
        if len(f) and (f.min() < 0 or f.max() >= len(v)):
            raise ValueError("mesh faces index vertices that do not exist")

    def transformed(self, rotation: np.ndarray | None = None, translation: Sequence[float] = (0.0, 0.0, 0.0),
                    scale: Sequence[float] = (1.0, 1.0, 1.0)) -> "Mesh":
        """x -> rotation @ (scale * x) + translation; a negative scale determinant flips the faces to stay outward."""
        s = np.asarray(scale, dtype=float)
        if s.shape != (3,) or np.any(s == 0):
            raise ValueError(f"scale needs 3 non-zero numbers, got {scale}")
        v = self.vertices * s
        r = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
        v = v @ r.T + np.asarray(translation, dtype=float)
        faces = self.faces[:, ::-1] if np.prod(s) * np.linalg.det(r) < 0 else self.faces
        return Mesh(v, np.ascontiguousarray(faces))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) corners of the axis-aligned bounding box."""
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def extents(self) -> np.ndarray:
        lo, hi = self.bounds()
        return hi - lo


def combine(meshes: Sequence[Mesh]) -> Mesh:
    """One mesh holding the shells of all ``meshes`` (a union without merging overlaps)."""
    if not meshes:
        raise ValueError("nothing to combine")
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return Mesh(np.concatenate([m.vertices for m in meshes]),
                np.concatenate([m.faces + o for m, o in zip(meshes, offsets)]).astype(np.int64))


def rotation(axis: str, angle: float) -> np.ndarray:
    """3x3 rotation matrix about the body axis 'x' | 'y' | 'z' by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    if axis == "x":
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    if axis == "y":
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    if axis == "z":
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    raise ValueError(f"rotation axis must be 'x', 'y' or 'z', got {axis!r}")


def _signed_volumes(mesh: Mesh) -> np.ndarray:
    a, b, c = (mesh.vertices[mesh.faces[:, k]] for k in range(3))
    return np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0


def _outward(mesh: Mesh) -> Mesh:
    """The same closed shell, faces flipped if its signed volume is negative."""
    return mesh if _signed_volumes(mesh).sum() > 0 else Mesh(mesh.vertices, np.ascontiguousarray(mesh.faces[:, ::-1]))


def _segments_cross(p: np.ndarray, q: np.ndarray, r: np.ndarray, s: np.ndarray) -> bool:
    def orient(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
        return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
    return (orient(p, q, r) * orient(p, q, s) < 0) and (orient(r, s, p) * orient(r, s, q) < 0)


def revolve(profile: Sequence[Sequence[float]], segments: int = 48, phase: float = 0.0) -> Mesh:
    """The solid swept by a profile polyline of (radius, z) points around the z axis.

    The profile starts and ends on the axis (radius 0) and has radius > 0 in between; together with the axis it
    must bound a simple polygon. ``segments`` points around (6 gives a hexagonal prism), the first at ``phase`` rad.
    """
    prof = np.asarray(profile, dtype=float)
    if prof.ndim != 2 or prof.shape[1] != 2 or len(prof) < 3:
        raise ValueError(f"a profile needs at least 3 (radius, z) points, got shape {prof.shape}")
    if prof[0, 0] != 0.0 or prof[-1, 0] != 0.0 or np.any(prof[1:-1, 0] <= 0.0):
        raise ValueError("a revolved profile must start and end on the axis (radius 0) with radius > 0 between")
    if int(segments) < 3:
        raise ValueError(f"revolve needs at least 3 segments, got {segments}")
    closed = np.vstack([prof, prof[:1]])
    n = len(closed) - 1
    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue
            if _segments_cross(closed[i], closed[i + 1], closed[j], closed[j + 1]):
                raise ValueError(f"the revolved profile crosses itself (segments {i} and {j})")
    ring = prof[1:-1]
    k, m = len(ring), int(segments)
    angles = phase + 2.0 * np.pi * np.arange(m) / m
    ring_xyz = np.stack([ring[:, None, 0] * np.cos(angles)[None, :], ring[:, None, 0] * np.sin(angles)[None, :],
                         np.repeat(ring[:, None, 1], m, axis=1)], axis=-1).reshape(-1, 3)
    vertices = np.vstack([[0.0, 0.0, prof[0, 1]], ring_xyz, [0.0, 0.0, prof[-1, 1]]])
    idx = 1 + np.arange(k * m).reshape(k, m)
    nxt = np.roll(idx, -1, axis=1)
    faces = [np.stack([np.zeros(m, int), nxt[0], idx[0]], axis=1)]
    for i in range(k - 1):
        faces.append(np.stack([idx[i], nxt[i], nxt[i + 1]], axis=1))
        faces.append(np.stack([idx[i], nxt[i + 1], idx[i + 1]], axis=1))
    faces.append(np.stack([np.full(m, len(vertices) - 1), idx[-1], nxt[-1]], axis=1))
    return _outward(Mesh(vertices, np.concatenate(faces).astype(np.int64)))


def cylinder(radius: float, height: float, segments: int = 32, bevel: float = 0.0) -> Mesh:
    """A cylinder on the z axis from z = 0 to ``height``, its two rims chamfered by ``bevel`` metres."""
    r, h, b = float(radius), float(height), float(bevel)
    if not (r > 0 and h > 0 and 0 <= b < min(r, h / 2)):
        raise ValueError(f"a cylinder needs radius, height > 0 and 0 <= bevel < min(radius, height/2), got {r, h, b}")
    if b > 0:
        return revolve([(0, 0), (r - b, 0), (r, b), (r, h - b), (r - b, h), (0, h)], segments)
    return revolve([(0, 0), (r, 0), (r, h), (0, h)], segments)


def _band(half: float, radius: float, steps: int) -> np.ndarray:
    """Grid coordinates along one box axis: the flat part and ``steps`` cells in each rounded band."""
    if radius <= 0:
        return np.array([-half, half])
    inner = half - radius
    theta = np.linspace(0.0, np.pi / 4.0, steps + 1)
    edge = inner + radius * np.tan(theta)
    edge[-1] = half  # exactly, so that the faces of the box share their edge vertices
    coords = np.concatenate([-edge[::-1], edge]) if inner > 0 else np.concatenate([-edge[:0:-1], edge])
    return np.unique(coords)


def rounded_box(size: Sequence[float], radius: float = 0.0, steps: int = 3, chamfer: bool = False) -> Mesh:
    """A box of full ``size`` (x, y, z) centred at the origin, its edges rounded (or chamfered) by ``radius``."""
    half = np.asarray(size, dtype=float) / 2.0
    r = float(radius)
    if half.shape != (3,) or np.any(half <= 0):
        raise ValueError(f"a box needs 3 positive sizes, got {size}")
    if not 0 <= r <= half.min():
        raise ValueError(f"edge radius must be in [0, half the smallest side], got {r} for {tuple(size)}")
    coords = [_band(h, r, 1 if chamfer else steps) for h in half]
    verts, faces = [], []
    count = 0
    for axis in range(3):
        a, b = [k for k in range(3) if k != axis]
        ua, ub = coords[a], coords[b]
        for sign in (-1.0, 1.0):
            ga, gb = np.meshgrid(ua, ub, indexing="ij")
            pts = np.zeros((ga.size, 3))
            pts[:, axis] = sign * half[axis]
            pts[:, a], pts[:, b] = ga.ravel(), gb.ravel()
            ids = count + np.arange(ga.size).reshape(ga.shape)
            q = np.stack([ids[:-1, :-1], ids[1:, :-1], ids[1:, 1:], ids[:-1, 1:]], axis=-1).reshape(-1, 4)
            tri = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
            local = tri - count
            normal = np.cross(pts[local[:, 1]] - pts[local[:, 0]], pts[local[:, 2]] - pts[local[:, 0]])[:, axis]
            tri[normal * sign < 0] = tri[normal * sign < 0][:, ::-1]
            verts.append(pts)
            faces.append(tri)
            count += len(pts)
    mesh = weld(Mesh(np.concatenate(verts), np.concatenate(faces)))
    v = mesh.vertices
    if r > 0:
        core = np.clip(v, -(half - r), half - r)
        d = v - core
        norm = np.abs(d).sum(axis=1) if chamfer else np.linalg.norm(d, axis=1)
        corner = norm > 1e-12
        v = v.copy()
        v[corner] = core[corner] + r * d[corner] / norm[corner, None]
    return Mesh(v, mesh.faces)


def weld(mesh: Mesh, decimals: int = 10) -> Mesh:
    """Merge vertices at the same position (after rounding) and drop the triangles that collapse."""
    keys = np.round(mesh.vertices, decimals)
    unique, inverse = np.unique(keys, axis=0, return_inverse=True)
    faces = inverse.reshape(-1)[mesh.faces]
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    return Mesh(unique, faces[keep].astype(np.int64))


def _frames(path: np.ndarray, up: np.ndarray, closed: bool) -> tuple[np.ndarray, np.ndarray]:
    if closed:
        tangent = np.roll(path, -1, axis=0) - np.roll(path, 1, axis=0)
    else:
        tangent = np.gradient(path, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    side = np.cross(up, tangent)
    if np.any(np.linalg.norm(side, axis=1) < 1e-9):
        raise ValueError("a tube's path must never run parallel to its 'up' vector")
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    return side, np.cross(tangent, side)


def tube(path: Sequence[Sequence[float]], radius: float | Sequence[float], sides: int = 16, closed: bool = False,
         up: Sequence[float] = (0.0, 0.0, 1.0), aspect: float = 1.0, phase: float = 0.0) -> Mesh:
    """A tube of circular (or, with ``aspect`` != 1, elliptical) cross-section along a polyline.

    ``radius`` is one number or one per path point; ``closed`` joins the last point to the first (a ring), otherwise
    both ends are capped flat. The cross-section's axes are ``up`` x tangent and the normal to both; ``aspect``
    scales the latter (an elliptical tube flattened along ``up`` when < 1). The first point of each cross-section
    lies ``phase`` rad from the first axis.
    """
    pts = np.asarray(path, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < (3 if closed else 2):
        raise ValueError(f"a tube needs a path of (x, y, z) points, got shape {pts.shape}")
    radii = np.broadcast_to(np.asarray(radius, dtype=float), (len(pts),))
    if np.any(radii <= 0) or aspect <= 0:
        raise ValueError("tube radii and aspect must be > 0")
    side, normal = _frames(pts, np.asarray(up, dtype=float), closed)
    phi = phase + 2.0 * np.pi * np.arange(int(sides)) / int(sides)
    rings = (pts[:, None, :] + radii[:, None, None] * (np.cos(phi)[None, :, None] * side[:, None, :]
                                                       + aspect * np.sin(phi)[None, :, None] * normal[:, None, :]))
    k, m = len(pts), int(sides)
    idx = np.arange(k * m).reshape(k, m)
    nxt = np.roll(idx, -1, axis=1)
    rows = range(k) if closed else range(k - 1)
    faces = []
    for i in rows:
        j = (i + 1) % k
        faces.append(np.stack([idx[i], nxt[i], nxt[j]], axis=1))
        faces.append(np.stack([idx[i], nxt[j], idx[j]], axis=1))
    vertices = rings.reshape(-1, 3)
    if not closed:
        start, end = len(vertices), len(vertices) + 1
        vertices = np.vstack([vertices, pts[0], pts[-1]])
        faces.append(np.stack([np.full(m, start), nxt[0], idx[0]], axis=1))
        faces.append(np.stack([np.full(m, end), idx[-1], nxt[-1]], axis=1))
    return _outward(Mesh(vertices, np.concatenate(faces).astype(np.int64)))


def prism(outline: Sequence[Sequence[float]], thickness: float) -> Mesh:
    """A convex (x, y) outline extruded from z = 0 to ``thickness``."""
    xy = np.asarray(outline, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 3 or not thickness > 0:
        raise ValueError("a prism needs >= 3 (x, y) outline points and a thickness > 0")
    edges = np.roll(xy, -1, axis=0) - xy
    turns = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
    if not (np.all(turns > 0) or np.all(turns < 0)):
        raise ValueError("a prism outline must be strictly convex")
    n = len(xy)
    centre = xy.mean(axis=0)
    bottom = np.column_stack([xy, np.zeros(n)])
    top = np.column_stack([xy, np.full(n, float(thickness))])
    vertices = np.vstack([bottom, top, [*centre, 0.0], [*centre, float(thickness)]])
    i = np.arange(n)
    j = (i + 1) % n
    faces = np.concatenate([np.stack([i, j, n + j], 1), np.stack([i, n + j, n + i], 1),
                            np.stack([np.full(n, 2 * n), j, i], 1), np.stack([np.full(n, 2 * n + 1), n + i, n + j], 1)])
    return _outward(Mesh(vertices, faces.astype(np.int64)))


# --------------------------------------------------------------------------------------------- checks, mass
def shells(mesh: Mesh) -> list[np.ndarray]:
    """Face indices of each connected shell (triangles sharing vertices), in order of their first face."""
    n = len(mesh.vertices)
    edges = np.concatenate([mesh.faces[:, [0, 1]], mesh.faces[:, [1, 2]]])
    graph = csr_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    _, vertex_labels = connected_components(graph, directed=False)
    labels = vertex_labels[mesh.faces[:, 0]]
    _, first = np.unique(labels, return_index=True)
    return [np.flatnonzero(labels == labels[i]) for i in np.sort(first)]


def mesh_problems(mesh: Mesh) -> list[str]:
    """What keeps ``mesh`` from being a set of closed, outward-oriented shells with positive volume (empty: none)."""
    problems = []
    f = mesh.faces
    if len(f) == 0:
        return ["the mesh has no faces"]
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    n = len(mesh.vertices)
    codes = directed[:, 0] * n + directed[:, 1]
    uniq, counts = np.unique(codes, return_counts=True)
    if np.any(counts > 1):
        problems.append(f"{int((counts > 1).sum())} edges are used twice in the same direction (inconsistent winding)")
    reverse = directed[:, 1] * n + directed[:, 0]
    missing = ~np.isin(reverse, uniq)
    if missing.any():
        problems.append(f"{int(missing.sum())} edges have no opposite edge (holes)")
    a, b, c = (mesh.vertices[f[:, k]] for k in range(3))
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    if np.any(areas < 1e-14):
        problems.append(f"{int((areas < 1e-14).sum())} triangles have no area")
    vols = _signed_volumes(mesh)
    for k, shell in enumerate(shells(mesh)):
        if vols[shell].sum() <= 0:
            problems.append(f"shell {k} has volume {vols[shell].sum():.3g} m^3 (inside out or flat)")
    return problems


@dataclass(frozen=True)
class MassProperties:
    """Of a solid of unit density: volume (m^3), centroid (m), inertia about the centroid (m^5, times density)."""

    volume: float
    centroid: np.ndarray
    inertia: np.ndarray


def mass_properties(mesh: Mesh) -> MassProperties:
    """Volume, centroid and inertia tensor of the closed mesh (sum over tetrahedra from the origin to each face)."""
    a, b, c = (mesh.vertices[mesh.faces[:, k]] for k in range(3))
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    volume = det.sum() / 6.0
    if not volume > 0:
        raise ValueError(f"mesh volume is {volume:.3g} m^3; the mesh must be closed and outward-oriented")
    s = a + b + c
    centroid = (det[:, None] * s).sum(axis=0) / (24.0 * volume)
    # second moments: integral of x_i x_j over each tetrahedron (origin, a, b, c)
    second = (np.einsum("k,ki,kj->ij", det, a, a) + np.einsum("k,ki,kj->ij", det, b, b)
              + np.einsum("k,ki,kj->ij", det, c, c) + np.einsum("k,ki,kj->ij", det, s, s)) / 120.0
    second -= volume * np.outer(centroid, centroid)
    inertia = np.trace(second) * np.eye(3) - second
    return MassProperties(float(volume), centroid, inertia)
