"""Procedural surface appearance of household objects: colours and a small texture image, UVs and shading normals.

The texture (plain, stripes or smooth noise in two colours) is written as a PNG and referenced by the OBJ's .mtl
(``map_Kd``); pybullet's TinyRenderer and its OpenGL renderer both draw it. UVs come from a cylindrical projection
about the vertical axis (turned objects) or a box projection (everything else), normalised to the bounding box.
"""
from __future__ import annotations

import colorsys
import struct
import zlib
from dataclasses import dataclass

import numpy as np

from sim_bridge.household.draw import Draw
from sim_bridge.household.mesh import Mesh

TEXTURE_KINDS = ("plain", "stripes", "noise")
PROJECTIONS = ("cylindrical", "box")
TEXTURE_PX = 64
NOISE_GRID = 8
CREASE_DEG = 40.0


@dataclass(frozen=True)
class Texture:
    """kind: one of TEXTURE_KINDS; base / accent: RGB 0..255; stripes: bands over the object's height;
    duty: fraction of a band in the accent colour; noise: NOISE_GRID x NOISE_GRID values in [0, 1)."""

    kind: str
    base: tuple[int, int, int]
    accent: tuple[int, int, int]
    stripes: int
    duty: float
    noise: tuple[float, ...]

    def __post_init__(self) -> None:
        if self.kind not in TEXTURE_KINDS:
            raise ValueError(f"texture kind {self.kind!r} is not one of {TEXTURE_KINDS}")


def _rgb(hue: float, saturation: float, value: float) -> tuple[int, int, int]:
    r, g, b = colorsys.hsv_to_rgb(hue % 1.0, saturation, value)
    return (int(round(r * 255)), int(round(g * 255)), int(round(b * 255)))


def draw_texture(d: Draw, kinds: tuple[str, ...], hue: tuple[float, float]) -> Texture:
    """A texture of one of ``kinds`` whose base hue lies in ``hue`` (may pass 1.0; wraps around)."""
    kind = d.choice(kinds)
    h, s, v = d.uniform(*hue), d.uniform(0.35, 0.95), d.uniform(0.35, 0.95)
    base = _rgb(h, s, v)
    accent = _rgb(h + d.uniform(-0.15, 0.15), s * d.uniform(0.3, 1.0), min(1.0, v * d.uniform(0.5, 1.4)))
    stripes, duty = d.integer(2, 8), d.uniform(0.2, 0.6)
    noise = tuple(round(d.unit(), 4) for _ in range(NOISE_GRID * NOISE_GRID))
    return Texture(kind, base, accent, stripes, round(duty, 4), noise)


def texture_image(texture: Texture, size: int = TEXTURE_PX) -> np.ndarray:
    """(size, size, 3) uint8 image; rows run along v (the object's height for stripes)."""
    base, accent = np.asarray(texture.base, float), np.asarray(texture.accent, float)
    if texture.kind == "plain":
        mix = np.zeros((size, size))
    elif texture.kind == "stripes":
        v = (np.arange(size) + 0.5) / size
        mix = np.repeat(((v * texture.stripes) % 1.0 < texture.duty).astype(float)[:, None], size, axis=1)
    else:
        grid = np.asarray(texture.noise).reshape(NOISE_GRID, NOISE_GRID)
        pos = (np.arange(size) + 0.5) / size * NOISE_GRID
        i0 = np.floor(pos).astype(int) % NOISE_GRID
        i1 = (i0 + 1) % NOISE_GRID  # periodic, so that the image tiles without a seam
        w = pos - np.floor(pos)
        w = w * w * (3.0 - 2.0 * w)
        rows = grid[i0] * (1.0 - w)[:, None] + grid[i1] * w[:, None]
        mix = 0.7 * (rows[:, i0] * (1.0 - w)[None, :] + rows[:, i1] * w[None, :])
    image = base[None, None, :] * (1.0 - mix[..., None]) + accent[None, None, :] * mix[..., None]
    return np.clip(np.round(image), 0, 255).astype(np.uint8)


def png_bytes(image: np.ndarray) -> bytes:
    """An 8-bit RGB PNG file of the image (no metadata, so the bytes depend on the pixels alone)."""
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"png_bytes needs an (H, W, 3) uint8 image, got {image.shape} {image.dtype}")
    h, w, _ = image.shape
    raw = b"".join(b"\x00" + image[row].tobytes() for row in range(h))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 9))
            + chunk(b"IEND", b""))


def corner_uvs(mesh: Mesh, projection: str) -> np.ndarray:
    """(M, 3, 2) texture coordinates of every face corner."""
    if projection not in PROJECTIONS:
        raise ValueError(f"projection {projection!r} is not one of {PROJECTIONS}")
    lo, hi = mesh.bounds()
    size = np.maximum(hi - lo, 1e-9)
    corners = mesh.vertices[mesh.faces]
    rel = (corners - lo) / size
    if projection == "cylindrical":
        centre = (lo + hi) / 2.0
        u = (np.arctan2(corners[..., 1] - centre[1], corners[..., 0] - centre[0]) / (2.0 * np.pi)) % 1.0
        wrap = (u.max(axis=1) - u.min(axis=1)) > 0.5  # faces across the seam: keep their corners together
        u[wrap] = np.where(u[wrap] < 0.5, u[wrap] + 1.0, u[wrap])
        return np.stack([u, rel[..., 2]], axis=-1)
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    axis = np.argmax(np.abs(normal), axis=1)
    first = np.where(axis == 0, 1, 0)
    second = np.where(axis == 2, 1, 2)
    rows = np.arange(len(corners))
    return np.stack([rel[rows, :, first[rows]], rel[rows, :, second[rows]]], axis=-1)


def corner_normals(mesh: Mesh, crease_deg: float = CREASE_DEG) -> np.ndarray:
    """(M, 3, 3) unit shading normals per face corner: the area-weighted mean of the normals of the faces around the
    corner's vertex that lie within ``crease_deg`` of the corner's own face (sharp edges stay sharp)."""
    f = mesh.faces
    corners = mesh.vertices[f]
    weighted = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    unit = weighted / np.maximum(np.linalg.norm(weighted, axis=1, keepdims=True), 1e-30)
    vertex = f.ravel()
    face_of = np.repeat(np.arange(len(f)), 3)
    order = np.argsort(vertex, kind="stable")
    counts = np.bincount(vertex, minlength=len(mesh.vertices))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    per_corner = counts[vertex]
    first = np.repeat(np.arange(len(vertex)), per_corner)
    offset = np.arange(len(first)) - np.repeat(np.cumsum(per_corner) - per_corner, per_corner)
    other = face_of[order[starts[vertex[first]] + offset]]
    close = np.einsum("ij,ij->i", unit[face_of[first]], unit[other]) >= np.cos(np.radians(crease_deg))
    normals = np.zeros((len(vertex), 3))
    np.add.at(normals, first[close], weighted[other[close]])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)
    return normals.reshape(-1, 3, 3)
