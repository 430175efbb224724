"""Which object to grasp: one (object, grasp) from the per-object list by a policy.

Policies (`POLICIES`), over objects with ``isolated`` and ``near_depth_m`` (`graspseg_ros.instances`):

* 'isolated_first': among the objects of the first non-empty group (isolated ones, then the rest) that have grasps,
  the one whose best grasp has the highest quality (Fast UOIS).
* 'closest_to_camera': the objects within ``depth_tie_m`` of the closest one tie and the highest quality wins.
* 'best_quality': the single highest-quality grasp of all objects (ties: the closer object).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol, Sequence

from graspseg_ros.instances import depth_sort_key

POLICIES = ("isolated_first", "closest_to_camera", "best_quality")

def check_policy(policy: str) -> str:
    if policy not in POLICIES:
        raise ValueError(f"unknown policy {policy!r}; expected one of {POLICIES}")
    return policy


# ----------------------------------------------------------------------------------------------------------------
# One (object, grasp)
# ----------------------------------------------------------------------------------------------------------------


class _ObjectLike(Protocol):
    instance_id: int
    isolated: bool
    near_depth_m: float
    grasps: Sequence[Any]  # each with a float ``quality``


@dataclass(frozen=True)
class Selection:
    """The chosen object (an entry of the per-object list) and its grasp."""

    object: Any
    grasp: Any

    @property
    def instance_id(self) -> int:
        return int(self.object.instance_id)


def _best(obj: _ObjectLike) -> Any:
    return max(obj.grasps, key=lambda g: float(g.quality))


def select_grasp(objects: Sequence[_ObjectLike], policy: str = "isolated_first",
                 depth_tie_m: float = 0.005) -> Selection | None:
    """One (object, grasp) from per-object lists (e.g. `matching.ObjectSummary`) by ``policy`` (module docstring).

    Objects without grasps are skipped; None when no object has a grasp. Within an object the grasp with the highest
    quality is taken.
    """
    check_policy(policy)
    if not (math.isfinite(depth_tie_m) and depth_tie_m >= 0):
        raise ValueError(f"depth_tie_m must be >= 0 m, got {depth_tie_m}")
    candidates = [o for o in objects if len(o.grasps) > 0]
    if not candidates:
        return None

    def by_quality(pool: Sequence[_ObjectLike]) -> Selection:
        obj = max(pool, key=lambda o: (float(_best(o).quality), -depth_sort_key(o.near_depth_m), -o.instance_id))
        return Selection(obj, _best(obj))

    if policy == "isolated_first":
        isolated = [o for o in candidates if o.isolated]
        return by_quality(isolated or candidates)
    if policy == "closest_to_camera":
        closest = min(depth_sort_key(o.near_depth_m) for o in candidates)
        if math.isinf(closest):
            return by_quality(candidates)
        return by_quality([o for o in candidates if depth_sort_key(o.near_depth_m) <= closest + depth_tie_m])
    return by_quality(candidates)
