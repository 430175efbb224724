"""Box-shaped household objects lying on their largest face: box, book, remote, phone."""
from __future__ import annotations

import numpy as np

from sim_bridge.household.draw import Draw, Shape
from sim_bridge.household.mesh import combine, cylinder, rounded_box


def box(d: Draw) -> Shape:
    variant = d.choice(("rounded", "chamfered"))
    thin = d.uniform(0.02, 0.065)
    middle = d.uniform(max(thin, 0.03), 0.12)
    long = d.uniform(max(middle, 0.05), 0.2)
    limit = min(0.012, thin / 3.0) if variant == "rounded" else min(0.008, thin / 4.0)
    mesh = rounded_box((long, middle, thin), d.uniform(0.002, limit), 3, chamfer=variant == "chamfered")
    return Shape(mesh, variant, (("thickness", thin), ("width", middle)))


def book(d: Draw) -> Shape:
    variant = d.choice(("hardcover", "paperback"))
    height = d.uniform(0.14, 0.24)
    width = d.uniform(0.1, 0.17)
    thick = d.uniform(0.012, 0.05)
    if variant == "paperback":
        return Shape(rounded_box((height, width, thick), 0.0015), variant, (("thickness", thick),))
    cover = d.uniform(0.0025, 0.0035)
    parts = [rounded_box((height, width, cover), 0.001).transformed(translation=(0.0, 0.0, z))
             for z in (cover / 2.0 - thick / 2.0, thick / 2.0 - cover / 2.0)]
    parts.append(rounded_box((height, cover * 1.5, thick), cover * 0.7).transformed(
        translation=(0.0, -width / 2.0 + cover * 0.75, 0.0)))
    parts.append(rounded_box((height - 0.006, width - 0.005, thick - 2.0 * cover + 0.001), 0.0005).transformed(
        translation=(0.0, -0.0005, 0.0)))
    return Shape(combine(parts), variant, (("thickness", thick),))


def remote(d: Draw) -> Shape:
    variant = d.choice(("tv", "slim"))
    length = d.uniform(0.14, 0.21) if variant == "tv" else d.uniform(0.12, 0.16)
    width = d.uniform(0.04, 0.055) if variant == "tv" else d.uniform(0.035, 0.045)
    thick = d.uniform(0.018, 0.026) if variant == "tv" else d.uniform(0.012, 0.017)
    radius = min(thick * 0.45, 0.008)
    parts = [rounded_box((length, width, thick), radius).transformed(translation=(0.0, 0.0, thick / 2.0))]
    button_r = d.uniform(0.003, 0.0045)
    rows = d.integer(2, 4)
    for x in np.linspace(-0.32, 0.05, rows) * length:
        for y in (-width * 0.22, width * 0.22):
            parts.append(cylinder(button_r, d.uniform(0.0015, 0.0025) + 0.001, 10).transformed(
                translation=(x, y, thick - 0.001)))
    pad_r = min(d.uniform(0.01, 0.015), width / 2.0 - radius - 0.002)
    parts.append(cylinder(pad_r, 0.0025, 20, bevel=0.0008).transformed(translation=(0.25 * length, 0.0, thick - 0.001)))
    return Shape(combine(parts), variant, (("width", width), ("thickness", thick)))


def phone(d: Draw) -> Shape:
    variant = d.choice(("rounded", "chamfered"))
    length, width, thick = d.uniform(0.12, 0.165), d.uniform(0.055, 0.07), d.uniform(0.007, 0.011)
    radius = thick * 0.48 if variant == "rounded" else thick * 0.3
    body = rounded_box((length, width, thick), radius, 4, chamfer=variant == "chamfered").transformed(
        translation=(0.0, 0.0, thick / 2.0))
    bump_w = d.uniform(0.015, 0.03)
    bump_h = d.uniform(0.001, 0.002)
    bump = rounded_box((bump_w, bump_w, bump_h + 0.001), min(0.004, (bump_h + 0.001) / 2.0)).transformed(
        translation=(length / 2.0 - bump_w / 2.0 - 0.008, width / 2.0 - bump_w / 2.0 - 0.006,
                     thick + (bump_h - 0.001) / 2.0))
    return Shape(combine([body, bump]), variant, (("width", width), ("thickness", thick)))


BUILDERS = {"box": box, "book": book, "remote": remote, "phone": phone}
