"""Selection method ``largest_first``: the object that covers the most pixels and has a grasp, its best grasp."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

from graspseg_ros.matching.selection import Selection
from graspseg_ros.registry import register
from graspseg_ros.settings import setting


@dataclass(frozen=True)
class LargestFirstConfig:
    min_pixels: int = setting(0, "objects covering fewer pixels are never chosen")


@register("selection", "largest_first", LargestFirstConfig,
          summary="the object covering the most pixels that has a grasp, then its best grasp")
@dataclass(frozen=True)
class LargestFirst:
    config: LargestFirstConfig

    def select(self, objects: Sequence[Any]) -> Selection | None:
        pool = [o for o in objects if o.grasps and o.pixel_count >= self.config.min_pixels]
        if not pool:
            return None
        chosen = max(pool, key=lambda o: (o.pixel_count, -o.instance_id))
        return Selection(chosen, max(chosen.grasps, key=lambda g: float(g.quality)))
