"""The alignment's debug image (RGB uint8): each view with its alignment point and monozone, then the final view with
the instances, the target's mask outline, the other candidates (cyan) and the chosen grasp (green)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import cv2
import numpy as np

from graspseg_ros.visualization import colourise_depth, draw_grasp, instance_overlay

PANEL_HEIGHT_PX = 240
_WHITE, _MAGENTA = (255, 255, 255), (255, 0, 255)


@dataclass(frozen=True)
class AlignmentView:
    """One view the alignment looked at: its depth (m), the point it aligned on ((u, v, z) or None) and the window
    it searched ((x0, y0, x1, y1), None: the whole image)."""

    depth_m: np.ndarray
    point: tuple[float, float, float] | None
    window: tuple[int, int, int, int] | None


def view_panel(view: AlignmentView) -> np.ndarray:
    """The coloured depth with the image centre (cross), the window and the alignment point (circle)."""
    img = colourise_depth(view.depth_m)
    h, w = view.depth_m.shape
    cv2.drawMarker(img, (w // 2, h // 2), _WHITE, cv2.MARKER_CROSS, 20, 1)
    if view.window is not None:
        cv2.rectangle(img, view.window[:2], (view.window[2] - 1, view.window[3] - 1), _WHITE, 1)
    if view.point is not None:
        cv2.circle(img, (int(round(view.point[0])), int(round(view.point[1]))), 6, _MAGENTA, 2)
    return img


def debug_image(views: Sequence[AlignmentView], depth_m: np.ndarray, labels: np.ndarray | None,
                result: Any) -> np.ndarray:
    """The panels side by side, each scaled to `PANEL_HEIGHT_PX`; ``result``: an `isgd.ISGDResult` or None."""
    panels = [view_panel(v) for v in views]
    final = colourise_depth(depth_m)
    if labels is not None:
        final = instance_overlay(final, labels)
    if result is not None and result.mask.any():
        edges = cv2.morphologyEx(result.mask.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
        final[edges] = _MAGENTA
        for g in result.candidates[1:]:
            final = draw_grasp(final, g.rectangle, (255, 255, 0))
        if result.grasp is not None:
            final = draw_grasp(final, result.grasp.rectangle, (0, 255, 0))
    panels.append(final)
    scaled = [cv2.resize(p, (int(p.shape[1] * PANEL_HEIGHT_PX / p.shape[0]), PANEL_HEIGHT_PX)) for p in panels]
    return np.ascontiguousarray(np.hstack(scaled))
