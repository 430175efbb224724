"""Registered segmentation methods: ``fast_uois`` (the U-Net + adaptive clustering of Fast UOIS, the default) and
``geometric`` (table plane, heights and depth edges; no network)."""
from __future__ import annotations

from dataclasses import dataclass

from graspseg_ros.registry import register
from graspseg_ros.runtime.fused_graph import NETWORK_GRAPHS
from graspseg_ros.runtime.precision import PRECISIONS
from graspseg_ros.segmentation.clustering import SEEDING_MODES, TUNED_CLUSTERING
from graspseg_ros.segmentation.geometric import GeometricConfig
from graspseg_ros.segmentation.table_plane import TablePlaneConfig
from graspseg_ros.settings import setting

DEFAULT_WEIGHTS = "fast_uois_household.pt"


@dataclass(frozen=True)
class FastUOISConfig:
    weights: str = setting("", "checkpoint: '' = the shipped fast_uois_household.pt (run at 192x144), a shipped file "
                               "name (fast_uois_lowres.pt, fast_uois.pt, fast_uois_lite.pt) or a path")
    inference_width_px: int = setting(0, "the net runs at this width and the labels are upsampled (0 x 0: the "
                                         "checkpoint's own size)")
    inference_height_px: int = setting(0, "the net's working height (0 x 0: the checkpoint's own size)")
    kernel_size_px: int = setting(13, "k of the adaptive seeding's k x k max-pooling, at the working size")
    seeding: str = setting(TUNED_CLUSTERING.seeding, "seeds of the mean shift: adaptive (Fast UOIS), distance "
                                                     "(UOIS-Net-3D's 300 farthest points) or random",
                           choices=SEEDING_MODES)
    sigma_m: float = setting(TUNED_CLUSTERING.sigma, "Gaussian mean-shift bandwidth (the paper: 0.02)")
    merge_radius_m: float = setting(TUNED_CLUSTERING.merge_radius, "modes closer than this are one instance (the "
                                                                   "paper: 0.05)")
    seed_spacing_m: float = setting(TUNED_CLUSTERING.seed_spacing, "seeds closer than this in vote space are "
                                                                   "dropped before the mean shift (the paper: 0)")
    density_spread_m: float = setting(TUNED_CLUSTERING.density_spread, "a vote farther than this from a "
                                      "4-neighbour's vote is unsteady and leaves the density (the paper: 0)")
    unsteady_weight: float = setting(TUNED_CLUSTERING.unsteady_weight, "weight of the unsteady votes in the "
                                                                       "density (0: left out, 1: as steady ones)")
    min_cluster_fraction: float = setting(500.0 / (640 * 480), "clusters smaller than this share of the image "
                                                               "are dropped (500 px at 640x480)")
    label_upsampling: str = setting("depth", "labels to the input size: depth (near borders the nearest working "
                                             "pixel in 3D) or nearest", choices=("depth", "nearest"))
    table_margin_m: float = setting(TablePlaneConfig.margin_m, "object pixels this close to the table plane "
                                    "(RANSAC on the net's table pixels) become background unless their instance "
                                    "encloses them (table_keep_enclosed); 0: off, as the paper")
    table_inlier_m: float = setting(TablePlaneConfig.inlier_m, "RANSAC inlier threshold of the table plane")
    table_ransac_iterations: int = setting(TablePlaneConfig.iterations, "RANSAC hypotheses of the table plane")
    table_keep_enclosed: bool = setting(TablePlaneConfig.keep_enclosed, "object pixels near the table plane that "
                                        "their own instance's pixels off it enclose (a bowl's inner bottom) stay "
                                        "object; false: every near pixel becomes background")
    fill_invalid: bool = setting(True, "invalid depth pixels (a stereo camera's holes and shadows) take their "
                                       "nearest valid pixel's point before the net, which never saw holes")
    threads: int = setting(2, "torch threads")
    precision: str = setting("auto", "auto: bf16 only where the CPU has native bf16 (AVX512-BF16 / AMX), else "
                                     "float32", choices=PRECISIONS)
    network_graph: str = setting("auto", "auto: a oneDNN-fused graph of the net in float32, eager in bf16",
                                 choices=NETWORK_GRAPHS)

    def __post_init__(self) -> None:
        size = (self.inference_width_px, self.inference_height_px)
        if (size[0] > 0) != (size[1] > 0) or min(size) < 0:
            raise ValueError(f"inference_width_px and inference_height_px must both be > 0 or both 0 (the "
                             f"checkpoint's size), got {size[0]} x {size[1]}")


@register("segmentation", "fast_uois", FastUOISConfig, default=True,
          summary="Fast UOIS: U-Net centre offsets from depth, adaptive-seed mean shift, table-plane removal")
def fast_uois(config: FastUOISConfig, **_context: object):
    """The `FastUOISSegmenter` of ``config`` (it has ``segment_frame``)."""
    from graspseg_ros.paths import resolve_weights
    from graspseg_ros.segmentation.clustering import ClusteringConfig
    from graspseg_ros.segmentation.segmenter import FastUOISSegmenter

    size = (config.inference_width_px, config.inference_height_px)
    clustering = ClusteringConfig(seeding=config.seeding, kernel_size=config.kernel_size_px, sigma=config.sigma_m,
                                  merge_radius=config.merge_radius_m, seed_spacing=config.seed_spacing_m,
                                  density_spread=config.density_spread_m, unsteady_weight=config.unsteady_weight)
    table = TablePlaneConfig(margin_m=config.table_margin_m, inlier_m=config.table_inlier_m,
                             iterations=config.table_ransac_iterations, keep_enclosed=config.table_keep_enclosed)
    return FastUOISSegmenter(resolve_weights(config.weights, DEFAULT_WEIGHTS),
                             inference_size=size if size[0] > 0 else None, clustering=clustering,
                             threads=config.threads, bf16=config.precision,
                             min_cluster_fraction=config.min_cluster_fraction,
                             label_upsampling=config.label_upsampling, table_plane=table,
                             network_graph=config.network_graph, fill_invalid=config.fill_invalid)


@register("segmentation", "geometric", GeometricConfig,
          summary="no learning: RANSAC table plane, points above it, connected components cut at depth edges")
def geometric(config: GeometricConfig, **_context: object):
    """The `GeometricSegmenter` of ``config`` (it has ``segment_frame``)."""
    from graspseg_ros.segmentation.geometric import GeometricSegmenter

    return GeometricSegmenter(config)
