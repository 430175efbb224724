"""Collision shapes of household objects: convex hulls of the visual mesh, shell by shell.

A shell that is convex (its hull is at most CONVEX_TOLERANCE larger) is its own hull; any other shell goes through
pybullet's V-HACD (``p.vhacd``). V-HACD's first voxel grid has 64 cells along a side and is refined only when
``resolution`` asks for far more voxels than that gives: a flat shell such as a plate gets millions of voxels (a
minute), the same shell stretched to a cube voxels coarser than its wall. Each shell is therefore stretched until
its shorter sides are at least 1 / STRETCH_RATIO of its longest, decomposed, and the hulls shrunk back (an affine
map keeps them convex). Hulls have at most MAX_HULL_VERTICES.
"""
from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np
import pybullet as p
from scipy.spatial import ConvexHull

from sim_bridge.household.mesh import Mesh, mass_properties, shells

CONVEX_TOLERANCE = 0.02
MAX_HULL_VERTICES = 64
# V-HACD settings (its output depends on the input alone); about 0.5-2.5 s per non-convex shell on one core.
VHACD_PARAMS = {"resolution": 100000, "depth": 20, "concavity": 0.0025, "planeDownsampling": 8,
                "convexhullDownsampling": 8, "alpha": 0.05, "beta": 0.05, "gamma": 0.00125, "pca": 0, "mode": 0,
                "maxNumVerticesPerCH": MAX_HULL_VERTICES, "minVolumePerCH": 0.0001, "convexhullApproximation": 1}
# 2: bowls and plates in about 2 s with collision walls at most ~4-6 mm thicker than the visual ones
STRETCH_RATIO = 2.0
# how far (m) the hulls' bounding box may differ from the visual mesh's, per side
BOUNDS_TOLERANCE = 0.003


@dataclass(frozen=True)
class Hull:
    """A convex piece: vertices (N, 3) m and outward triangles (M, 3)."""

    vertices: np.ndarray
    faces: np.ndarray


def _hull_of(points: np.ndarray) -> Hull:
    """The convex hull of the points with at most MAX_HULL_VERTICES (farthest-point subsampled), faces outward."""
    pts = points[ConvexHull(points).vertices]
    if len(pts) > MAX_HULL_VERTICES:
        chosen = [int(np.argmax(np.linalg.norm(pts - pts.mean(axis=0), axis=1)))]
        dist = np.linalg.norm(pts - pts[chosen[0]], axis=1)
        while len(chosen) < MAX_HULL_VERTICES:
            chosen.append(int(np.argmax(dist)))
            dist = np.minimum(dist, np.linalg.norm(pts - pts[chosen[-1]], axis=1))
        pts = pts[np.sort(chosen)]
    hull = ConvexHull(pts)
    used = np.unique(hull.simplices)
    remap = np.full(len(pts), -1)
    remap[used] = np.arange(len(used))
    pts, faces = pts[used], remap[hull.simplices]
    a, b, c = (pts[faces[:, k]] for k in range(3))
    outward = np.einsum("ij,ij->i", np.cross(b - a, c - a), hull.equations[:, :3]) > 0
    faces[~outward] = faces[~outward][:, ::-1]
    return Hull(pts, faces.astype(np.int64))


@contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence the C library's stdout (V-HACD prints its progress there)."""
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(devnull)
        os.close(saved)


def _read_obj_groups(path: Path) -> list[np.ndarray]:
    """Vertex arrays of the 'o' groups of an OBJ written by V-HACD."""
    groups: list[list[list[float]]] = []
    for line in path.read_text().splitlines():
        if line.startswith("o ") or (line.startswith("v ") and not groups):
            groups.append([])
        if line.startswith("v "):
            groups[-1].append([float(x) for x in line.split()[1:4]])
    return [np.asarray(g) for g in groups if len(g) >= 4]


def vhacd_hulls(mesh: Mesh, workdir: Path) -> list[Hull]:
    """V-HACD of one closed shell, voxelised stretched to a cube (see module docstring)."""
    lo, hi = mesh.bounds()
    size = np.maximum(hi - lo, 1e-6)
    stretch = np.maximum(size, size.max() / STRETCH_RATIO) / size
    centre = (lo + hi) / 2.0
    cube = (mesh.vertices - centre) * stretch
    src, dst, log = workdir / "vhacd_in.obj", workdir / "vhacd_out.obj", workdir / "vhacd.log"
    lines = [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in cube] + [f"f {a} {b} {c}" for a, b, c in mesh.faces + 1]
    src.write_text("\n".join(lines) + "\n")
    with _quiet_stdout():
        p.vhacd(str(src), str(dst), str(log), **VHACD_PARAMS)
    if not dst.is_file():
        raise RuntimeError("V-HACD wrote no output")
    groups = _read_obj_groups(dst)
    for path in (src, dst, log):
        path.unlink(missing_ok=True)
    if not groups:
        raise RuntimeError("V-HACD returned no convex hulls")
    return [_hull_of(g / stretch + centre) for g in groups]


def convex_decomposition(mesh: Mesh) -> list[Hull]:
    """Convex hulls covering the mesh: convex shells as they are, the other shells through V-HACD."""
    hulls: list[Hull] = []
    with tempfile.TemporaryDirectory(prefix="graspseg_vhacd_") as tmp:
        for faces in shells(mesh):
            used = np.unique(mesh.faces[faces])
            remap = np.full(len(mesh.vertices), -1)
            remap[used] = np.arange(len(used))
            shell = Mesh(mesh.vertices[used], remap[mesh.faces[faces]])
            hull = ConvexHull(shell.vertices)
            if hull.volume <= (1.0 + CONVEX_TOLERANCE) * mass_properties(shell).volume:
                hulls.append(_hull_of(shell.vertices))
            else:
                hulls.extend(vhacd_hulls(shell, Path(tmp)))
    return hulls


def hull_problems(hulls: list[Hull], mesh: Mesh) -> list[str]:
    """What is wrong with a decomposition of ``mesh`` (empty: nothing): no hulls, a flat hull, or a bounding box
    more than BOUNDS_TOLERANCE off the mesh's on some side (a sunk or floating object, a missing part)."""
    if not hulls:
        return ["no convex hulls"]
    problems = []
    for k, h in enumerate(hulls):
        a, b, c = (h.vertices[h.faces[:, i]] for i in range(3))
        if not np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0 > 1e-10:
            problems.append(f"hull {k} has no volume")
    pts = np.concatenate([h.vertices for h in hulls])
    lo, hi = mesh.bounds()
    off = np.maximum(np.abs(pts.min(axis=0) - lo), np.abs(pts.max(axis=0) - hi))
    if np.any(off > BOUNDS_TOLERANCE):
        problems.append(f"hull bounds differ from the mesh's by up to {off.max() * 1000:.1f} mm")
    return problems


def hulls_obj(hulls: list[Hull]) -> str:
    """The hulls as one OBJ text with an 'o' group per hull (pybullet makes a compound of convex shapes of it)."""
    lines, base = [], 1
    for k, h in enumerate(hulls):
        lines.append(f"o hull_{k}")
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in h.vertices]
        lines += [f"f {a} {b} {c}" for a, b, c in h.faces + base]
        base += len(h.vertices)
    return "\n".join(lines) + "\n"
