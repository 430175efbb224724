"""Household tools as unions of a handle and a head: spoon, fork, spatula, screwdriver, brush, hammer, clamp, scissors.

Each lies on the table the way one puts it down: flat parts (spoon bowl, fork head, spatula blade, scissors) on the
table, the handle rising slightly or resting on its flat side.
"""
from __future__ import annotations

import numpy as np

from sim_bridge.household.draw import Draw, Shape
from sim_bridge.household.mesh import Mesh, combine, cylinder, prism, revolve, rotation, rounded_box, tube
from sim_bridge.household.revolved import dish_profile


def _tilted_handle(start: np.ndarray, length: float, width: float, thickness: float, tilt: float,
                   direction: float = 1.0) -> Mesh:
    """A flat rounded bar from ``start`` (its end's centre) along +x (or -x), rising by ``tilt`` rad."""
    bar = rounded_box((length, width, thickness), min(thickness, width) * 0.45)
    axis = np.array([direction * np.cos(tilt), 0.0, np.sin(tilt)])
    return bar.transformed(rotation("y", -direction * tilt), start + axis * length / 2.0)


def spoon(d: Draw) -> Shape:
    variant = d.choice(("table", "tea"))
    radius = d.uniform(0.017, 0.022) if variant == "table" else d.uniform(0.013, 0.016)
    aspect = d.uniform(1.3, 1.6)
    depth = d.uniform(0.008, 0.013) if variant == "table" else d.uniform(0.006, 0.009)
    wall = d.uniform(0.0025, 0.003)
    bowl = revolve(dish_profile(radius, radius * 0.35, depth, wall, wall, d.uniform(0.8, 1.0), 12), 32)
    bowl = bowl.transformed(scale=(aspect, 1.0, 1.0))
    length = d.uniform(0.10, 0.14) if variant == "table" else d.uniform(0.075, 0.1)
    width = d.uniform(0.011, 0.017)
    thickness = d.uniform(0.0028, 0.004)
    start = np.array([aspect * radius - 0.004, 0.0, depth])
    handle = _tilted_handle(start, length, width, thickness, np.radians(d.uniform(5.0, 12.0)))
    return Shape(combine([bowl, handle]), variant, (("handle", width),))


def fork(d: Draw) -> Shape:
    variant = d.choice(("four_tines", "three_tines"))
    tines = 4 if variant == "four_tines" else 3
    head_w = d.uniform(0.022, 0.028)
    head_len = d.uniform(0.02, 0.03)
    thickness = d.uniform(0.0028, 0.0035)
    tine_len = d.uniform(0.025, 0.04)
    tine_w = d.uniform(0.0028, 0.0034)
    width = d.uniform(0.011, 0.016)
    outline = [(-head_len, -width / 2.0), (0.0, -head_w / 2.0), (0.0, head_w / 2.0), (-head_len, width / 2.0)]
    parts = [prism(outline, thickness)]
    for y in np.linspace(-(head_w - tine_w) / 2.0, (head_w - tine_w) / 2.0, tines):
        parts.append(rounded_box((tine_len + 0.002, tine_w, thickness), min(tine_w, thickness) * 0.45).transformed(
            translation=(tine_len / 2.0 - 0.001, y, thickness / 2.0)))
    length = d.uniform(0.10, 0.14)
    start = np.array([-head_len + 0.003, 0.0, thickness / 2.0])
    parts.append(_tilted_handle(start, length, width, thickness * 1.15, np.radians(d.uniform(6.0, 12.0)), -1.0))
    return Shape(combine(parts), variant, (("handle", width), ("head", head_w)))


def spatula(d: Draw) -> Shape:
    variant = d.choice(("turner", "tapered"))
    blade_l = d.uniform(0.06, 0.09)
    blade_w = d.uniform(0.055, 0.08)
    blade_t = d.uniform(0.0025, 0.004)
    if variant == "turner":
        blade = rounded_box((blade_l, blade_w, blade_t), blade_t * 0.45).transformed(
            translation=(blade_l / 2.0, 0.0, blade_t / 2.0))
    else:
        neck_w = blade_w * d.uniform(0.4, 0.6)
        blade = prism([(0.0, -neck_w / 2.0), (blade_l, -blade_w / 2.0), (blade_l, blade_w / 2.0),
                       (0.0, neck_w / 2.0)], blade_t)
    neck_len = d.uniform(0.025, 0.04)
    rise = np.radians(d.uniform(15.0, 28.0))
    neck_r = d.uniform(0.004, 0.006)
    s = np.linspace(0.0, 1.0, 6)
    neck_path = np.column_stack([0.004 - neck_len * np.cos(rise) * s, np.zeros_like(s),
                                 blade_t / 2.0 + neck_len * np.sin(rise) * s])
    neck = tube(neck_path, neck_r, 10, up=(0.0, 1.0, 0.0), aspect=0.6)
    handle_w = d.uniform(0.016, 0.024)
    handle_t = d.uniform(0.012, 0.018)
    handle_l = min(d.uniform(0.09, 0.13), 0.24 - blade_l - neck_len)
    start = neck_path[-1] + np.array([0.004, 0.0, 0.0])
    handle = _tilted_handle(start, handle_l, handle_w, handle_t, np.radians(d.uniform(3.0, 8.0)), -1.0)
    return Shape(combine([blade, neck, handle]), variant, (("handle", handle_t), ("handle_side", handle_w)))


def screwdriver(d: Draw) -> Shape:
    variant = d.choice(("flat", "cross"))
    sides = d.choice((6, 8, 12))
    grip_r = d.uniform(0.011, 0.017)
    grip_l = d.uniform(0.07, 0.11)
    profile = [(0.0, 0.0), (grip_r * 0.8, 0.0), (grip_r, 0.008), (grip_r, grip_l - 0.012), (grip_r * 0.6, grip_l),
               (0.0, grip_l)]
    grip = revolve(profile, sides, phase=np.pi / sides)
    shaft_r = d.uniform(0.0025, 0.004)
    shaft_l = d.uniform(0.06, 0.12)
    shaft = cylinder(shaft_r, shaft_l + 0.003, 12).transformed(translation=(0.0, 0.0, grip_l - 0.003))
    tip_z = grip_l + shaft_l
    if variant == "flat":
        tip = rounded_box((shaft_r * 2.6, shaft_r * 0.7, 0.01), shaft_r * 0.3).transformed(
            translation=(0.0, 0.0, tip_z + 0.004))
    else:
        tip = revolve([(0.0, tip_z - 0.002), (shaft_r, tip_z - 0.002), (0.0, tip_z + 0.008)], 12)
    mesh = combine([grip, shaft, tip]).transformed(rotation("y", np.pi / 2.0))
    return Shape(mesh, variant, (("handle", 2.0 * grip_r * np.cos(np.pi / sides)), ("shaft", 2.0 * shaft_r)))


def brush(d: Draw) -> Shape:
    variant = d.choice(("scrub", "handled"))
    bristle_h = d.uniform(0.012, 0.02)
    if variant == "scrub":
        size = (d.uniform(0.09, 0.14), d.uniform(0.04, 0.065), d.uniform(0.015, 0.025))
        head = size
        parts = []
    else:
        head = (d.uniform(0.05, 0.07), d.uniform(0.035, 0.05), d.uniform(0.015, 0.02))
        handle_w, handle_t = d.uniform(0.015, 0.022), d.uniform(0.01, 0.015)
        start = np.array([head[0] / 2.0 - 0.01, 0.0, bristle_h + head[2] * 0.5])
        parts = [_tilted_handle(start, d.uniform(0.1, 0.15), handle_w, handle_t, np.radians(d.uniform(4.0, 10.0)))]
    block = rounded_box(head, 0.004).transformed(translation=(0.0, 0.0, bristle_h - 0.001 + head[2] / 2.0))
    bristles = rounded_box((head[0] - 0.006, head[1] - 0.006, bristle_h), 0.002).transformed(
        translation=(0.0, 0.0, bristle_h / 2.0))
    widths = (("block", head[1]),) if variant == "scrub" else (("handle", handle_w), ("head", head[1]))
    return Shape(combine([bristles, block] + parts), variant, widths)


def hammer(d: Draw) -> Shape:
    variant = d.choice(("claw", "mallet"))
    length = d.uniform(0.15, 0.22)
    handle_w, handle_t = d.uniform(0.02, 0.03), d.uniform(0.018, 0.026)
    handle = rounded_box((length, handle_w, handle_t), 0.006).transformed(translation=(length / 2.0, 0.0, 0.0))
    head_l = d.uniform(0.07, 0.11)
    if variant == "claw":
        cross = d.uniform(0.022, 0.03)
        head = rounded_box((cross, head_l, cross), 0.003).transformed(translation=(length - cross / 2.0, 0.0, 0.0))
        size = cross
    else:
        radius = d.uniform(0.018, 0.026)
        head = cylinder(radius, head_l, 24, bevel=0.003).transformed(
            rotation("x", np.pi / 2.0), (length - radius * 0.9, head_l / 2.0, 0.0))
        size = 2.0 * radius
    return Shape(combine([handle, head]), variant, (("handle", handle_w), ("head", size)))


def clamp(d: Draw) -> Shape:
    variant = d.choice(("c_clamp", "bar_clamp"))
    thick = d.uniform(0.012, 0.02)
    z = thick / 2.0
    if variant == "c_clamp":
        spine_l, spine_w = d.uniform(0.06, 0.1), d.uniform(0.013, 0.02)
        jaw_l, jaw_w = d.uniform(0.04, 0.065), d.uniform(0.01, 0.016)
        parts = [rounded_box((spine_w, spine_l, thick), 0.003).transformed(translation=(0.0, 0.0, z))]
        for s in (-1.0, 1.0):
            parts.append(rounded_box((jaw_l, jaw_w, thick), 0.003).transformed(
                translation=(jaw_l / 2.0, s * (spine_l - jaw_w) / 2.0, z)))
        screw_r = min(d.uniform(0.003, 0.005), thick / 2.0 - 0.001)
        screw_x = jaw_l - 0.008
        screw_len = spine_l * 0.75
        parts.append(cylinder(screw_r, screw_len, 12).transformed(
            rotation("x", -np.pi / 2.0), (screw_x, -spine_l / 2.0 - 0.012, z)))
        parts.append(cylinder(screw_r * 0.8, 0.03, 10).transformed(
            rotation("y", np.pi / 2.0), (screw_x - 0.015, -spine_l / 2.0 - 0.01, z)))
        widths = (("spine", spine_w), ("jaw", jaw_w))
    else:
        bar_l, bar_w = d.uniform(0.14, 0.22), d.uniform(0.012, 0.018)
        jaw_l, jaw_w = d.uniform(0.05, 0.08), d.uniform(0.012, 0.018)
        parts = [rounded_box((bar_l, bar_w, thick * 0.6), 0.002).transformed(translation=(0.0, 0.0, z))]
        slide = d.uniform(-0.2, 0.3) * bar_l
        for x in (-bar_l / 2.0 + jaw_w / 2.0, slide):
            parts.append(rounded_box((jaw_w, jaw_l, thick), 0.003).transformed(translation=(x, jaw_l / 2.0 - 0.006, z)))
        grip_r = thick / 2.0
        parts.append(cylinder(grip_r, d.uniform(0.06, 0.09), 16, bevel=0.002).transformed(
            rotation("x", np.pi / 2.0), (slide + jaw_w / 2.0 + grip_r, 0.0, z)))
        widths = (("bar", bar_w), ("jaw", jaw_w))
    return Shape(combine(parts), variant, widths)


def scissors(d: Draw) -> Shape:
    variant = d.choice(("office", "kitchen"))
    blade_l = d.uniform(0.06, 0.09) if variant == "office" else d.uniform(0.08, 0.11)
    blade_w = d.uniform(0.012, 0.018)
    blade_t = d.uniform(0.0018, 0.0025)
    ring_r = d.uniform(0.003, 0.0045)
    ring_a, ring_b = d.uniform(0.012, 0.02), d.uniform(0.009, 0.013)
    opening = np.radians(d.uniform(4.0, 12.0))
    back = 0.012
    parts = []
    for k, s in enumerate((-1.0, 1.0)):
        outline = [(-back, -blade_w / 2.0), (blade_l, -0.0012), (blade_l, 0.0012), (-back, blade_w / 2.0)]
        blade = prism(outline, blade_t).transformed(rotation("z", s * opening / 2.0),
                                                    (0.0, 0.0, ring_r - blade_t + k * blade_t))
        centre = np.array([-back - ring_a + ring_r, -s * (ring_b + 0.003), ring_r])
        phi = np.linspace(0.0, 2.0 * np.pi, 28, endpoint=False)
        loop = centre + np.column_stack([ring_a * np.cos(phi), ring_b * np.sin(phi), np.zeros_like(phi)])
        ring = tube(loop, ring_r, 10, closed=True)
        joint = np.array([[-back + 0.004, -s * blade_w * 0.2, ring_r],
                          [centre[0] + ring_a * 0.6, centre[1] + s * ring_b * 0.75, ring_r]])
        parts += [blade, ring, tube(joint, ring_r * 0.9, 10)]
    parts.append(cylinder(0.0035, 2.0 * blade_t + 0.001, 12).transformed(translation=(0.0, 0.0, ring_r - blade_t)))
    return Shape(combine(parts), variant, (("blades", blade_w), ("handles", 2.0 * (2.0 * ring_b + 0.003 + ring_r))))


BUILDERS = {"spoon": spoon, "fork": fork, "spatula": spatula, "screwdriver": screwdriver, "brush": brush,
            "hammer": hammer, "clamp": clamp, "scissors": scissors}
