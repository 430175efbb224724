"""Household objects turned about their vertical axis: bowl, plate, cup, mug, bottle, can, jar.

Bowls, plates, cups and mugs are hollow: their profile runs up the outside, over a rounded rim and down the inside,
offset inwards by the wall thickness along the normal.
"""
from __future__ import annotations

import numpy as np

from sim_bridge.household.draw import Draw, Shape
from sim_bridge.household.mesh import combine, revolve, rounded_box, tube

SEGMENTS = 40


def dish_profile(rim_radius: float, base_radius: float, height: float, wall: float, bottom: float,
                 roundness: float, points: int = 18) -> np.ndarray:
    """(radius, z) profile of a hollow dish standing on a flat base, from the axis under it to the axis inside it.

    The outer wall runs from (base_radius, 0) to (rim_radius, height): an elliptical quarter when ``roundness`` is 1,
    a straight cone when 0, a blend between. The inner wall lies ``wall`` m inside along the normal; the inside
    bottom is flat at z = ``bottom``; a half-round rim joins both walls at ``height``.
    """
    if not (0 < base_radius < rim_radius and height > 0 and 0 < wall < base_radius and wall <= bottom < height):
        raise ValueError(f"impossible dish: rim {rim_radius}, base {base_radius}, height {height}, wall {wall}, "
                         f"bottom {bottom}")
    t = np.linspace(0.0, np.pi / 2.0, points)
    spread = rim_radius - base_radius
    r = base_radius + spread * (roundness * np.sin(t) + (1.0 - roundness) * (1.0 - np.cos(t)))
    z = height * (1.0 - np.cos(t))
    outer = np.column_stack([r, z])
    tangent = np.gradient(outer, axis=0)
    normal = np.column_stack([tangent[:, 1], -tangent[:, 0]])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    inner = outer - wall * normal
    keep = [0]
    for i in range(1, len(inner)):  # an offset curve can fold back where the wall is more curved than thick
        if inner[i, 1] > inner[keep[-1], 1] + 1e-9:
            keep.append(i)
    inner = inner[keep]
    r_bottom = float(np.interp(bottom, inner[:, 1], inner[:, 0]))
    r_top = float(np.interp(height, inner[:, 1], inner[:, 0]))
    middle = inner[(inner[:, 1] > bottom + 1e-6) & (inner[:, 1] < height - 1e-6)]
    inner = np.vstack([[r_bottom, bottom], middle, [r_top, height]])
    centre, half = (rim_radius + r_top) / 2.0, (rim_radius - r_top) / 2.0
    arc = np.linspace(0.0, np.pi, 8)[1:-1]
    rim = np.column_stack([centre + half * np.cos(arc), height + half * np.sin(arc)])
    return np.vstack([[0.0, 0.0], outer, rim, inner[::-1], [0.0, bottom]])


def bowl(d: Draw) -> Shape:
    variant = d.choice(("round", "flared"))
    rim = d.uniform(0.055, 0.09)
    height = d.uniform(0.04, 0.065)
    base = rim * d.uniform(0.35, 0.55)
    wall = d.uniform(0.003, 0.006)
    roundness = d.uniform(0.75, 1.0) if variant == "round" else d.uniform(0.15, 0.45)
    mesh = revolve(dish_profile(rim, base, height, wall, wall * d.uniform(1.0, 1.5), roundness), SEGMENTS)
    return Shape(mesh, variant, (("rim_wall", wall), ("height", float(mesh.extents()[2]))))


def plate(d: Draw) -> Shape:
    variant = d.choice(("dinner", "soup"))
    rim = d.uniform(0.08, 0.12)
    height = d.uniform(0.015, 0.022) if variant == "dinner" else d.uniform(0.025, 0.035)
    base = rim * (d.uniform(0.55, 0.7) if variant == "dinner" else d.uniform(0.4, 0.55))
    wall = d.uniform(0.003, 0.006)
    mesh = revolve(dish_profile(rim, base, height, wall, wall * d.uniform(1.0, 1.3), d.uniform(0.3, 0.7)), 48)
    return Shape(mesh, variant, (("rim_wall", wall), ("height", float(mesh.extents()[2]))))


def cup(d: Draw) -> Shape:
    variant = d.choice(("tumbler", "paper"))
    rim = d.uniform(0.027, 0.034)
    base = rim * (d.uniform(0.8, 0.95) if variant == "tumbler" else d.uniform(0.65, 0.78))
    wall = d.uniform(0.003, 0.005) if variant == "tumbler" else 0.003
    height = d.uniform(0.07, 0.12)
    mesh = revolve(dish_profile(rim, base, height, wall, d.uniform(0.005, 0.009), d.uniform(0.0, 0.15)), SEGMENTS)
    return Shape(mesh, variant, (("body", base + rim), ("rim_wall", wall)))


def mug(d: Draw) -> Shape:
    variant = d.choice(("loop", "square"))
    rim = d.uniform(0.03, 0.042)
    height = d.uniform(0.075, 0.11)
    wall = d.uniform(0.004, 0.006)
    body = revolve(dish_profile(rim, rim * d.uniform(0.9, 0.97), height, wall, d.uniform(0.006, 0.01),
                                d.uniform(0.0, 0.1)), SEGMENTS)
    bar = d.uniform(0.005, 0.007)  # handle cross-section radius
    span = d.uniform(0.55, 0.75) * height  # vertical extent of the handle's centre line
    z_mid = height * d.uniform(0.48, 0.55)
    joint = rim - wall / 2.0
    if variant == "loop":
        radius = span / 2.0
        centre_x = rim + d.uniform(0.15, 0.45) * radius
        end = np.arccos(np.clip((joint - centre_x) / radius, -1.0, 1.0))
        phi = np.linspace(end, -end, 24)
        path = np.column_stack([centre_x + radius * np.cos(phi), np.zeros_like(phi), z_mid + radius * np.sin(phi)])
        handle = tube(path, bar, 14, up=(0.0, 1.0, 0.0), aspect=d.uniform(0.7, 1.0))
    else:
        reach = d.uniform(0.022, 0.032)
        side = 2.0 * bar
        arms = [rounded_box((reach + side / 2.0, side, side), bar * 0.6).transformed(
            translation=(joint + (reach + side / 2.0) / 2.0, 0.0, z_mid + s * span / 2.0)) for s in (-1.0, 1.0)]
        upright = rounded_box((side, side, span + side), bar * 0.6).transformed(translation=(joint + reach, 0, z_mid))
        handle = combine(arms + [upright])
    return Shape(combine([body, handle]), variant, (("handle", 2.0 * bar), ("body", 2.0 * rim)))


def bottle(d: Draw) -> Shape:
    variant = d.choice(("round", "conical", "long_neck"))
    radius = d.uniform(0.025, 0.034)
    total = d.uniform(0.15, 0.25)
    neck_r = d.uniform(0.01, 0.014)
    cap_r = neck_r + d.uniform(0.001, 0.003)
    cap_h = d.uniform(0.012, 0.022)
    neck_len = d.uniform(0.05, 0.07) if variant == "long_neck" else d.uniform(0.012, 0.03)
    below = total - cap_h - neck_len
    shoulder = below * (d.uniform(0.15, 0.25) if variant != "conical" else d.uniform(0.3, 0.4))
    body_top = below - shoulder
    foot = d.uniform(0.003, 0.006)
    s = np.linspace(0.0, 1.0, 10)[1:]
    ease = 0.5 - 0.5 * np.cos(np.pi * s) if variant != "conical" else s
    shoulder_pts = np.column_stack([radius + (neck_r - radius) * ease, body_top + shoulder * s])
    profile = np.vstack([[0.0, 0.0], [radius - foot, 0.0], [radius, foot], [radius, body_top], shoulder_pts,
                         [neck_r, below + neck_len], [cap_r, below + neck_len], [cap_r, total - 0.0015],
                         [cap_r - 0.0015, total], [0.0, total]])
    return Shape(revolve(profile, SEGMENTS), variant, (("body", 2.0 * radius), ("cap", 2.0 * cap_r)))


def can(d: Draw) -> Shape:
    variant = d.choice(("soda", "food"))
    r = d.uniform(0.026, 0.034)
    h = d.uniform(0.06, 0.13)
    wall: list[tuple[float, float]] = [(r, 0.006)]
    if variant == "food":
        for z in np.linspace(0.2, 0.8, d.integer(3, 6)) * h:
            wall += [(r, z - 0.003), (r - 0.001, z - 0.0015), (r - 0.001, z + 0.0015), (r, z + 0.003)]
        wall += [(r, h - 0.003), (r - 0.0005, h)]
        top = [(r - 0.003, h), (r - 0.003, h - 0.002), (0.0, h - 0.002)]
    else:
        wall += [(r, h - 0.012), (r - 0.005, h - 0.003), (r - 0.005, h)]
        top = [(r - 0.007, h), (r - 0.007, h - 0.003), (0.0, h - 0.003)]
    profile = [(0.0, 0.004), (r - 0.008, 0.001), (r - 0.005, 0.0), (r - 0.003, 0.0), *wall, *top]
    return Shape(revolve(profile, SEGMENTS), variant, (("body", 2.0 * r),))


def jar(d: Draw) -> Shape:
    variant = d.choice(("jam", "tall"))
    r = d.uniform(0.026, 0.033)
    body_h = d.uniform(0.045, 0.07) if variant == "jam" else d.uniform(0.08, 0.12)
    neck_r = r * d.uniform(0.8, 0.9)
    shoulder = d.uniform(0.006, 0.014)
    lid_r = neck_r + d.uniform(0.0015, 0.003)
    lid_h = d.uniform(0.01, 0.02)
    z_neck = body_h + shoulder + 0.003
    arc = np.linspace(0.0, np.pi / 2.0, 6)[1:-1]
    shoulder_pts = np.column_stack([neck_r + (r - neck_r) * np.cos(arc), body_h + shoulder * np.sin(arc)])
    profile = np.vstack([[0.0, 0.0], [r - 0.004, 0.0], [r - 0.0012, 0.0012], [r, 0.004], [r, body_h], shoulder_pts,
                         [neck_r, body_h + shoulder], [neck_r, z_neck], [lid_r, z_neck],
                         [lid_r, z_neck + lid_h - 0.002], [lid_r - 0.002, z_neck + lid_h], [0.0, z_neck + lid_h]])
    return Shape(revolve(profile, SEGMENTS), variant, (("body", 2.0 * r), ("lid", 2.0 * lid_r)))


BUILDERS = {"bowl": bowl, "plate": plate, "cup": cup, "mug": mug, "bottle": bottle, "can": can, "jar": jar}

