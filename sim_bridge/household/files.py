"""The files of a household object and its folder in the cache, ``<root>/<category>/<NNNN>/``.

``model.urdf`` (visual = visual.obj with visual.mtl and texture.png, collision = collision.obj, the convex hulls;
inertial from the mesh; ``<contact><lateral_friction>``). :func:`object_files` is a pure function of the key (fixed
float formatting, no time stamps), so every process and executor writes the same bytes; :func:`write_object` puts
them in place atomically (a temporary folder renamed), so processes may race on the same object.
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim_bridge.household.catalog import HouseholdObject, default_root, household_object, parse_key
from sim_bridge.household.collision import convex_decomposition, hull_problems, hulls_obj
from sim_bridge.household.texture import corner_normals, corner_uvs, png_bytes, texture_image

URDF_NAME = "model.urdf"
VISUAL_NAME = "visual.obj"
MATERIAL_NAME = "visual.mtl"
TEXTURE_NAME = "texture.png"
COLLISION_NAME = "collision.obj"


def object_dir(root: str | Path, key: str) -> Path:
    category, index = parse_key(key)
    return Path(root) / category / f"{index:04d}"


def urdf_path(root: str | Path | None, key: str) -> Path:
    """Where the instance's URDF lies below ``root`` (default :func:`default_root`)."""
    return object_dir(default_root() if root is None else root, key) / URDF_NAME


def _unique_rows(values: np.ndarray, decimals: int) -> tuple[np.ndarray, np.ndarray]:
    rounded = np.round(values.reshape(-1, values.shape[-1]), decimals) + 0.0  # + 0.0 turns -0.0 into 0.0
    return np.unique(rounded, axis=0, return_inverse=True)


def visual_obj(obj: HouseholdObject) -> str:
    """The textured visual mesh as OBJ text (positions in m, per-corner UVs and crease-angle shading normals)."""
    mesh = obj.mesh
    uvs, uv_index = _unique_rows(corner_uvs(mesh, obj.projection), 5)
    normals, normal_index = _unique_rows(corner_normals(mesh), 4)
    v, vt, vn = mesh.faces.reshape(-1) + 1, uv_index.reshape(-1) + 1, normal_index.reshape(-1) + 1
    lines = [f"# {obj.key}", f"mtllib {MATERIAL_NAME}", f"o {obj.category}_{obj.index:04d}"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in mesh.vertices]
    lines += [f"vt {a:.5f} {b:.5f}" for a, b in uvs]
    lines += [f"vn {a:.4f} {b:.4f} {c:.4f}" for a, b, c in normals]
    lines.append("usemtl household")
    corners = [f"{a}/{b}/{c}" for a, b, c in zip(v, vt, vn)]
    lines += [f"f {corners[i]} {corners[i + 1]} {corners[i + 2]}" for i in range(0, len(corners), 3)]
    return "\n".join(lines) + "\n"


def material_mtl() -> str:
    return ("newmtl household\nKa 0.000000 0.000000 0.000000\nKd 1.000000 1.000000 1.000000\n"
            f"Ks 0.100000 0.100000 0.100000\nNs 20.000000\nd 1.000000\nillum 2\nmap_Kd {TEXTURE_NAME}\n")


def principal_inertia(inertia: np.ndarray) -> tuple[np.ndarray, tuple[float, float, float]]:
    """(principal moments, roll-pitch-yaw of the principal axes in the body frame) of a symmetric 3x3 tensor.
    Off-diagonal terms below 1e-6 of the trace are taken as zero (the body axes are principal then)."""
    tensor = np.asarray(inertia, dtype=float)
    off = np.abs(tensor - np.diag(np.diag(tensor))).max()
    if off <= 1e-6 * np.trace(tensor):
        return np.diag(tensor).copy(), (0.0, 0.0, 0.0)
    moments, axes = np.linalg.eigh(tensor)
    for k in range(3):  # a fixed sign per axis, then a right-handed frame
        if axes[np.argmax(np.abs(axes[:, k])), k] < 0:
            axes[:, k] *= -1.0
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1.0
    pitch = float(np.arcsin(np.clip(-axes[2, 0], -1.0, 1.0)))
    if abs(np.cos(pitch)) < 1e-9:
        return moments, (0.0, pitch, float(np.arctan2(-axes[0, 1], axes[1, 1])))
    return moments, (float(np.arctan2(axes[2, 1], axes[2, 2])), pitch, float(np.arctan2(axes[1, 0], axes[0, 0])))


def model_urdf(obj: HouseholdObject) -> str:
    moments, rpy = principal_inertia(obj.inertia)
    cx, cy, cz = obj.centroid
    ixx, iyy, izz = moments
    return (f'<?xml version="1.0"?>\n<robot name="household_{obj.category}_{obj.index:04d}">\n'
            f'  <link name="base">\n'
            f'    <contact><lateral_friction value="{obj.friction:.4f}"/></contact>\n'
            f'    <inertial>\n'
            f'      <origin xyz="{cx:.6f} {cy:.6f} {cz:.6f}" rpy="{rpy[0]:.6f} {rpy[1]:.6f} {rpy[2]:.6f}"/>\n'
            f'      <mass value="{obj.mass:.6f}"/>\n'
            f'      <inertia ixx="{ixx:.6e}" ixy="0" ixz="0" iyy="{iyy:.6e}" iyz="0" izz="{izz:.6e}"/>\n'
            f'    </inertial>\n'
            f'    <visual><geometry><mesh filename="{VISUAL_NAME}"/></geometry></visual>\n'
            f'    <collision><geometry><mesh filename="{COLLISION_NAME}"/></geometry></collision>\n'
            f'  </link>\n</robot>\n')


@dataclass(frozen=True)
class ObjectFiles:
    """The file contents of one instance by file name, and how long its convex decomposition took (s)."""

    key: str
    files: dict[str, bytes]
    decomposition_s: float
    hulls: int


def object_files(key: str) -> ObjectFiles:
    """Every file of an instance, in memory. RuntimeError when the convex decomposition fails its check."""
    obj = household_object(key)
    start = time.perf_counter()
    hulls = convex_decomposition(obj.mesh)
    seconds = time.perf_counter() - start
    problems = hull_problems(hulls, obj.mesh)
    if problems:
        raise RuntimeError(f"collision shape of {key} failed its check: {'; '.join(problems)}")
    files = {URDF_NAME: model_urdf(obj).encode(), VISUAL_NAME: visual_obj(obj).encode(),
             MATERIAL_NAME: material_mtl().encode(), TEXTURE_NAME: png_bytes(texture_image(obj.texture)),
             COLLISION_NAME: hulls_obj(hulls).encode()}
    return ObjectFiles(key, files, seconds, len(hulls))


def write_object(root: str | Path, built: ObjectFiles) -> Path:
    """Write the files to ``<root>/<category>/<NNNN>/`` through a temporary folder renamed into place; when another
    process got there first, its folder stays. Returns the URDF path."""
    final = object_dir(root, built.key)
    final.parent.mkdir(parents=True, exist_ok=True)
    if (final / URDF_NAME).is_file():
        return final / URDF_NAME
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.tmp-", dir=final.parent))
    try:
        for name, data in built.files.items():
            (tmp / name).write_bytes(data)
        try:
            os.rename(tmp, final)
        except OSError:
            if not (final / URDF_NAME).is_file():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return final / URDF_NAME


@dataclass(frozen=True)
class BuildResult:
    """key, its URDF path, whether this call generated it, and the decomposition time (s; 0 when cached)."""

    key: str
    urdf: Path
    generated: bool
    decomposition_s: float


def build_object(key: str, root: str | Path | None = None) -> BuildResult:
    """The instance's URDF in the cache below ``root`` (default :func:`default_root`), generated if missing."""
    root = default_root() if root is None else Path(root)
    path = urdf_path(root, key)
    if path.is_file():
        return BuildResult(key, path, False, 0.0)
    built = object_files(key)
    return BuildResult(key, write_object(root, built), True, built.decomposition_s)
