"""Fast UOIS unseen-object instance segmentation (ROS-free): U-Net, adaptive clustering, losses, metrics.

Modules: `model` (network, checkpoints, input preparation), `clustering` (adaptive / distance / random seeding,
Gaussian mean shift), `postprocess` (mask clean-up), `segmenter` (the whole pipeline), `losses` (training),
`metrics` (UOIS overlap / boundary P/R/F).
"""
from graspseg_ros.segmentation.clustering import (ClusteringConfig, adaptive_seeds, cluster, distance_seeds,
                                                  mean_shift, merge_modes, random_seeds)
from graspseg_ros.checkpoints import CheckpointError

from graspseg_ros.segmentation.model import SegmentationUNet, UNetConfig, load_model, save_model
from graspseg_ros.segmentation.postprocess import PostprocessConfig, postprocess
from graspseg_ros.segmentation.segmenter import FastUOISSegmenter, SegmentationResult, Segmenter

__all__ = [
    "CheckpointError", "ClusteringConfig", "FastUOISSegmenter", "PostprocessConfig", "SegmentationResult",
    "SegmentationUNet", "Segmenter", "UNetConfig", "adaptive_seeds", "cluster", "distance_seeds", "load_model",
    "mean_shift", "merge_modes", "postprocess", "random_seeds", "save_model",
]
