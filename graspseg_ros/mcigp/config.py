"""`MonozoneConfig`: the settings of MCIGP's view alignment (``depth``, ``quality`` and ``fixed`` share them) and of
its instance-specific grasp detection (`isgd.ISGDConfig`, inherited)."""
from __future__ import annotations

from dataclasses import dataclass

from graspseg_ros.mcigp.alignment import MONOZONE_SIZE_PX
from graspseg_ros.mcigp.isgd import ISGDConfig
from graspseg_ros.settings import setting


@dataclass(frozen=True)
class MonozoneConfig(ISGDConfig):
    monozone_size_px: int = setting(MONOZONE_SIZE_PX, "side of the monozone, the square at the image centre that "
                                                      "D-MVA's later moves and Q-MVA search")
    depth_moves: int = setting(2, "D-MVA: moves to the monozone's minimum depth after the global one (the paper: 2)")
    max_moves: int = setting(3, "camera moves per request at most")
    max_targets: int = setting(10, "targets tried per request when one has no grasp (too wide, nothing fits)")
    max_retries: int = setting(1, "a target handed out again at the same place (its grasp failed) is retried this "
                                  "many times, then avoided until the memory is reset (the next scene)")
    target_radius_m: float = setting(0.03, "targets closer than this (world, horizontally) are the same object")
    table_lower_xy_m: tuple[float, ...] = setting((0.1, -0.6), "the workspace's lower world x, y: aligned points "
                                                               "and the camera stay over the table")
    table_upper_xy_m: tuple[float, ...] = setting((0.9, 0.6), "the workspace's upper world x, y")
    table_z_m: float = setting(0.0, "world height of the table top")
    min_object_height_m: float = setting(0.005, "above the table: lower points count as the table")
    max_object_height_m: float = setting(0.35, "above the table: higher points are not objects")
    min_camera_height_m: float = setting(0.25, "the camera stays at least this high above the table")
    max_camera_height_m: float = setting(0.8, "and at most this high")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.monozone_size_px < 1 or self.depth_moves < 0 or self.max_moves < 0 or self.max_retries < 0:
            raise ValueError(f"need monozone_size_px >= 1 and depth_moves, max_moves, max_retries >= 0, got "
                             f"{self.monozone_size_px}, {self.depth_moves}, {self.max_moves}, {self.max_retries}")
        if len(self.table_lower_xy_m) != 2 or len(self.table_upper_xy_m) != 2:
            raise ValueError(f"table_lower_xy_m and table_upper_xy_m are world (x, y), got {self.table_lower_xy_m} "
                             f"and {self.table_upper_xy_m}")
        if any(lo >= hi for lo, hi in zip(self.table_lower_xy_m, self.table_upper_xy_m)):
            raise ValueError(f"the table's lower x, y must lie below its upper ones, got {self.table_lower_xy_m} and "
                             f"{self.table_upper_xy_m}")
        if not (self.min_object_height_m < self.max_object_height_m
                and self.min_camera_height_m <= self.max_camera_height_m):
            raise ValueError("need min_object_height_m < max_object_height_m and min_camera_height_m <= "
                             "max_camera_height_m")
