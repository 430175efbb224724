"""Fruit (deformed spheres with low-frequency radial noise, and a banana) and toys made of 3-5 primitives."""
from __future__ import annotations

import numpy as np

from sim_bridge.household.draw import Draw, Shape
from sim_bridge.household.mesh import Mesh, combine, cylinder, revolve, rotation, rounded_box, tube


def _unit_vector(d: Draw) -> np.ndarray:
    z, angle = d.uniform(-1.0, 1.0), d.uniform(0.0, 2.0 * np.pi)
    s = np.sqrt(1.0 - z * z)
    return np.array([s * np.cos(angle), s * np.sin(angle), z])


def lumpy(mesh: Mesh, centre: np.ndarray, d: Draw, amplitude: float, terms: int = 4) -> Mesh:
    """The mesh with every vertex moved along its direction from ``centre`` by a relative amount: a sum of ``terms``
    cosines of that direction (spatial frequency 1.5-3 per radian), at most ``amplitude`` in total."""
    rel = mesh.vertices - centre
    dist = np.linalg.norm(rel, axis=1, keepdims=True)
    direction = rel / np.maximum(dist, 1e-12)
    factor = np.ones(len(rel))
    for _ in range(terms):
        axis, freq, shift = _unit_vector(d), d.uniform(1.5, 3.0), d.uniform(0.0, 2.0 * np.pi)
        factor += amplitude / terms * d.uniform(0.4, 1.0) * np.cos(freq * direction @ axis + shift)
    return Mesh(centre + rel * factor[:, None], mesh.faces)


def _round_profile(radius: np.ndarray, z: np.ndarray) -> np.ndarray:
    return np.column_stack([radius, z])


def fruit(d: Draw) -> Shape:
    variant = d.choice(("apple", "orange", "lemon", "pear", "banana"))
    t = np.linspace(0.0, np.pi, 18)[1:-1]
    if variant == "banana":
        bend = d.uniform(0.1, 0.15)
        sweep = min(np.radians(d.uniform(60.0, 90.0)), 0.19 / bend)
        thick = d.uniform(0.015, 0.019)
        phi = np.linspace(-sweep / 2.0, sweep / 2.0, 24)
        path = np.column_stack([bend * np.cos(phi), bend * np.sin(phi), np.zeros_like(phi)])
        radii = thick * (0.25 + 0.75 * np.sin(np.linspace(0.0, np.pi, len(phi))) ** 0.5)
        mesh = tube(path, radii, 5, phase=np.radians(18.0))
        return Shape(mesh, variant, (("body", 2.0 * thick),))
    if variant == "apple":
        r = d.uniform(0.028, 0.032)
        dimple = d.uniform(0.003, 0.006)
        profile = [(0.0, dimple * 0.6), *_round_profile(r * np.sin(t) * (1.0 - 0.08 * np.cos(t)), r * (1 - np.cos(t))),
                   (0.0, 2.0 * r - dimple)]
        amplitude = 0.05
    elif variant == "orange":
        r = d.uniform(0.027, 0.032)
        profile = [(0.0, 0.0), *_round_profile(r * np.sin(t), r * d.uniform(0.88, 1.0) * (1.0 - np.cos(t))),
                   (0.0, 2.0 * r * 0.94)]
        amplitude = 0.03
    elif variant == "lemon":
        r = d.uniform(0.021, 0.027)
        half = r * d.uniform(1.25, 1.5)
        tip = d.uniform(0.003, 0.005)
        profile = [(0.0, -tip), *_round_profile(r * np.sin(t), half * (1.0 - np.cos(t))), (0.0, 2.0 * half + tip)]
        amplitude = 0.03
    else:
        r = d.uniform(0.026, 0.032)
        top = r * d.uniform(0.5, 0.65)
        height = r * d.uniform(2.6, 3.1)
        s = np.linspace(0.0, 1.0, 24)[1:-1]
        w = np.clip((s - 0.3) / 0.45, 0.0, 1.0)
        w = w * w * (3.0 - 2.0 * w)
        profile = [(0.0, 0.0), *_round_profile(np.sin(np.pi * s) ** 0.6 * (r * (1 - w) + top * w), height * s),
                   (0.0, height)]
        amplitude = 0.04
    body = revolve(profile, 32)
    lo, hi = body.bounds()
    body = lumpy(body, (lo + hi) / 2.0, d, amplitude)
    if variant == "lemon":
        return Shape(body.transformed(rotation("y", np.pi / 2.0)), variant, (("body", 2.0 * r),))
    parts = [body]
    if variant in ("apple", "pear"):
        top_pole = body.vertices[-1]
        parts.append(cylinder(d.uniform(0.0015, 0.002), d.uniform(0.01, 0.015), 8).transformed(
            rotation("x", d.uniform(-0.3, 0.3)), top_pole - np.array([0.0, 0.0, 0.003])))
    return Shape(combine(parts), variant, (("body", 2.0 * r),))


def toy(d: Draw) -> Shape:
    variant = d.choice(("airplane", "car", "duck"))
    if variant == "airplane":
        length, radius = d.uniform(0.1, 0.19), d.uniform(0.01, 0.017)
        span, chord, wing_t = d.uniform(0.08, min(0.2, 1.1 * length)), d.uniform(0.022, 0.04), d.uniform(0.004, 0.007)
        arc = np.linspace(0.0, np.pi / 2.0, 6)[1:]
        nose = np.column_stack([radius * np.sin(arc), radius * (1.0 - np.cos(arc))])
        body = revolve([(0.0, 0.0), *nose, (radius, 0.7 * length), (0.35 * radius, length), (0.0, length)], 24)
        body = body.transformed(rotation("y", np.pi / 2.0))
        fin_h = d.uniform(0.02, 0.035)
        parts = [body,
                 rounded_box((chord, span, wing_t), wing_t * 0.45).transformed(translation=(0.4 * length, 0.0,
                                                                                            -0.35 * radius)),
                 rounded_box((0.5 * chord, 0.35 * span, wing_t), wing_t * 0.45).transformed(
                     translation=(0.88 * length, 0.0, 0.0)),
                 rounded_box((0.5 * chord, wing_t, fin_h), wing_t * 0.45).transformed(
                     translation=(0.9 * length, 0.0, 0.3 * radius + fin_h / 2.0))]
        return Shape(combine(parts), variant, (("fuselage", 2.0 * radius), ("wing", wing_t)))
    if variant == "car":
        length, width, height = d.uniform(0.08, 0.15), d.uniform(0.04, 0.065), d.uniform(0.02, 0.035)
        wheel = d.uniform(0.01, 0.016)
        z_body = 0.9 * wheel + height / 2.0
        cabin = (length * d.uniform(0.4, 0.55), width * 0.85, height * d.uniform(0.6, 0.9))
        parts = [rounded_box((length, width, height), 0.004).transformed(translation=(0.0, 0.0, z_body)),
                 rounded_box(cabin, 0.005).transformed(translation=(-0.05 * length, 0.0,
                                                                   z_body + height / 2.0 + cabin[2] / 2.0 - 0.002))]
        for x in (-0.32 * length, 0.32 * length):
            parts.append(cylinder(wheel, width + 0.006, 20, bevel=0.002).transformed(
                rotation("x", np.pi / 2.0), (x, (width + 0.006) / 2.0, wheel)))
        return Shape(combine(parts), variant, (("width", width),))
    a = d.uniform(0.03, 0.045)
    b, c = a * d.uniform(0.65, 0.8), a * d.uniform(0.6, 0.75)
    t = np.linspace(0.0, np.pi, 16)[1:-1]
    sphere = revolve([(0.0, -1.0), *np.column_stack([np.sin(t), -np.cos(t)]), (0.0, 1.0)], 28)
    head_r = a * d.uniform(0.4, 0.5)
    head_x, head_z = 0.55 * a, 1.55 * c + head_r * 0.5
    parts = [sphere.transformed(translation=(0.0, 0.0, c), scale=(a, b, c)),
             sphere.transformed(translation=(head_x, 0.0, head_z), scale=(head_r, head_r, head_r)),
             rounded_box((head_r, 0.8 * head_r, 0.35 * head_r), 0.3 * 0.35 * head_r).transformed(
                 translation=(head_x + head_r * 1.1, 0.0, head_z - 0.2 * head_r))]
    return Shape(combine(parts), variant, (("body", 2.0 * b), ("head", 2.0 * head_r)))


BUILDERS = {"fruit": fruit, "toy": toy}
