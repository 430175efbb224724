"""One camera frame as the library's stages take it: metric depth, intrinsics, optional colour and camera pose."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspseg_ros import contract
from graspseg_ros.camera_model import CameraIntrinsics, backproject


@dataclass(frozen=True)
class Frame:
    """``depth_m [H, W]`` float32 optical-frame Z in metres (NaN invalid), its ``intrinsics``, ``rgb [H, W, 3]`` uint8
    or None, the capture's ``stamp`` (s) and ``frame_id``, and the camera's world pose (position (3,), quaternion
    (4,) xyzw) when known."""

    depth_m: np.ndarray
    intrinsics: CameraIntrinsics
    rgb: np.ndarray | None = None
    stamp: float = 0.0
    frame_id: str = contract.CAMERA_OPTICAL_FRAME
    camera_pose: tuple[np.ndarray, np.ndarray] | None = None

    def __post_init__(self) -> None:
        depth = np.asarray(self.depth_m)
        if depth.ndim != 2:
            raise ValueError(f"depth must be [H, W], got shape {depth.shape}")
        if depth.shape != (self.intrinsics.height, self.intrinsics.width):
            raise ValueError(f"depth {depth.shape[::-1]} does not match the intrinsics "
                             f"{self.intrinsics.width}x{self.intrinsics.height}")
        if self.rgb is not None and np.asarray(self.rgb).shape[:2] != depth.shape:
            raise ValueError(f"colour {np.asarray(self.rgb).shape[1::-1]} does not match the depth {depth.shape[::-1]}")

    @property
    def shape(self) -> tuple[int, int]:
        return (self.intrinsics.height, self.intrinsics.width)

    def cloud(self) -> np.ndarray:
        """The organised cloud ``[H, W, 3]`` (m, camera optical frame, NaN invalid)."""
        return backproject(self.depth_m, self.intrinsics)
