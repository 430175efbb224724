"""Settings of the nodes' own I/O (not of a method): how large an image they take, whether they draw overlays."""
from __future__ import annotations

from dataclasses import dataclass

from graspseg_ros.settings import setting

MAX_IMAGE_PIXELS = 4096 * 3072


@dataclass(frozen=True)
class ImageInputConfig:
    max_image_pixels: int = setting(MAX_IMAGE_PIXELS, "larger images are refused with a warning")


@dataclass(frozen=True)
class ImageNodeConfig(ImageInputConfig):
    publish_overlay: bool = setting(True, "draw the result over the image when someone subscribes to the overlay")
