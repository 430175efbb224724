"""The Fast UOIS segmentation pipeline: organised cloud -> instance labels (ROS-free).

`FastUOISSegmenter.segment(xyz)` takes ``xyz [H, W, 3]`` float32 in the camera optical frame (metres, NaN =
invalid): resampling to the working size, the U-Net, clustering, clean-up, label upsampling and table-plane removal
(the class docstring). `run_network` and `instances_from_output` split it so that benchmarks can run several
clustering configurations on one network output. docs/segmentation.md describes the node's configuration.

Threads: on a shared 2-core machine start the process with ``OMP_WAIT_POLICY=PASSIVE`` (before torch is imported):
spin-waiting OpenMP threads make a 2-thread forward pass many times slower while another process keeps the cores
busy. Keep numpy's OpenBLAS on one thread too (`graspseg_ros.runtime.cpu_threads.limit_blas_threads`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch
from torch import nn

from graspseg_ros.camera_model import check_cloud
from graspseg_ros.runtime.fused_graph import check_network_graph, choose_network_graph, fuse_for_cpu
from graspseg_ros.runtime.precision import use_bf16

from graspseg_ros.segmentation.clustering import ClusteringConfig, cluster_with_info
from graspseg_ros.segmentation.model import (OBJECT, RESIZE_MODES, TABLE, SegmentationUNet, fill_invalid_nearest,
                                             load_model, prepare_input, resize_cloud, valid_mask)
from graspseg_ros.segmentation.postprocess import (PostprocessConfig, postprocess, relabel_sequential, resize_labels,
                                                   upsample_labels_by_depth)
from graspseg_ros.segmentation.table_plane import Plane, TablePlaneConfig, fit_table_plane, off_table

DEFAULT_INFERENCE_SIZE = (320, 240)
DEFAULT_MIN_CLUSTER_FRACTION = 500.0 / (640 * 480)
LABEL_UPSAMPLING = ("nearest", "depth")


@dataclass
class SegmentationResult:
    """labels [H, W] uint16 (0 = none, 1..K), semantic [H, W] uint8 (0 background, 1 table, 2 object), timings in ms
    ('preprocess', 'network', 'clustering', 'postprocess', 'total'), num_instances = K, info: extra counts
    ('num_seeds', 'num_votes', 'num_modes')."""

    labels: np.ndarray
    semantic: np.ndarray
    timings: dict[str, float]
    num_instances: int
    info: dict[str, int] = field(default_factory=dict)


@runtime_checkable
class Segmenter(Protocol):
    """Anything that turns an organised cloud [H, W, 3] (metres, NaN invalid) into a `SegmentationResult`."""

    def segment(self, xyz: np.ndarray) -> SegmentationResult:
        ...


@dataclass
class NetworkOutput:
    """Network result at the working resolution: xyz [h, w, 3] (NaN invalid), semantic [h, w] uint8,
    offsets [h, w, 3] float32 (metres), foreground [h, w] bool (object class and valid)."""

    xyz: np.ndarray
    semantic: np.ndarray
    offsets: np.ndarray
    foreground: np.ndarray


class FastUOISSegmenter:
    """Fast UOIS: U-Net + adaptive clustering + clean-up. `segment` runs:

    1. preprocess: resample to the working resolution ``inference_size = (width, height)`` (`resize_cloud`, nearest
       by default), holes filled from their nearest valid pixel (``fill_invalid``), any NaN left -> 0;
    2. network: the U-Net under ``torch.inference_mode`` and channels_last, in bf16 autocast where the CPU has native
       bf16 (`graspseg_ros.runtime.precision`), else in float32, there as a oneDNN-fused graph for the working size
       (``network_graph``, `graspseg_ros.runtime.fused_graph`; same outputs); semantic = argmax of the logits,
       foreground = object class on valid pixels;
    3. clustering: `cluster` (adaptive seeds by default) on the working-resolution cloud, offsets and foreground;
    4. postprocess: `postprocess` (open/close, largest component, minimum size, renumbering), then upsampling of
       labels and semantics to the input size: nearest (``label_upsampling='nearest'``) or, for the labels,
       depth-guided (``'depth'``, `postprocess.upsample_labels_by_depth`: near label borders each input pixel takes
       the label of the nearest working pixel in 3D);
    5. table-plane removal (``table_plane``, a `table_plane.TablePlaneConfig`): a plane fitted by RANSAC to the
       working-resolution points the net calls table; input pixels labelled as an object whose point lies within
       ``margin_m`` of it become 0 (and table in the semantics), except, with ``keep_enclosed``, those that their
       instance's pixels off the plane enclose (a bowl's inner bottom), and the labels are renumbered 1..K.

    Pixels that are invalid in the input get the label of their nearest working-resolution pixel (nearest
    upsampling), not 0; mask them with ``np.isfinite(xyz).all(-1)`` if only measured points are wanted.

    model: a checkpoint path (`load_model`) or a `SegmentationUNet` (put in eval mode and channels_last memory format
    in place; call ``.train()`` on it to resume training). inference_size: working (width, height); None ->
    the checkpoint metadata's 'inference_size' (a recommended working size) or else its 'input_size' (the training
    size) if present, else 320 x 240. clustering / postprocessing: configs.
    threads: torch intra-op threads to set (None leaves the global setting alone). bf16: bf16 autocast for the net:
    True / 'bf16', False / 'fp32', or 'auto' / None = only where the CPU has native bf16
    (`graspseg_ros.runtime.precision`). min_cluster_fraction: the minimum cluster size as a share of the working
    image's pixels (default 500 / (640 * 480), the paper's grasping setting), overriding
    ``clustering.min_cluster_pixels`` unless it is None. resize_mode: 'nearest' or 'area'. warmup_runs: dummy forward
    passes at construction (the first oneDNN calls are slow). label_upsampling: 'nearest' or 'depth' (step 4).
    table_plane: step 5 (None or a zero margin: off). network_graph: how the net runs: 'eager' (the module itself),
    'fused' (`graspseg_ros.runtime.fused_graph.fuse_for_cpu` for the working size; float32 only) or 'auto' = fused
    when the model was loaded here from a checkpoint and runs in float32, else eager (a module passed in may still be
    trained, and its weights would be copied into the graph). fill_invalid: invalid working-resolution pixels take
    their nearest valid neighbour's point before the net (`model.fill_invalid_nearest`; the net never saw holes).
    ``network_graph_used`` says which one runs.
    """

    def __init__(self, model: str | Path | nn.Module, inference_size: tuple[int, int] | None = None,
                 clustering: ClusteringConfig = ClusteringConfig(),
                 postprocessing: PostprocessConfig = PostprocessConfig(), threads: int | None = 2,
                 bf16: bool | str | None = "auto", min_cluster_fraction: float | None = DEFAULT_MIN_CLUSTER_FRACTION,
                 resize_mode: str = "nearest", warmup_runs: int = 1, label_upsampling: str = "nearest",
                 table_plane: TablePlaneConfig | None = None, network_graph: str = "auto",
                 fill_invalid: bool = True) -> None:
        metadata: dict = {}
        from_checkpoint = isinstance(model, (str, Path))
        if from_checkpoint:
            model, metadata = load_model(model)
        if not isinstance(model, SegmentationUNet):
            raise ValueError(f"model must be a checkpoint path or a SegmentationUNet, got {type(model).__name__}")
        if resize_mode not in RESIZE_MODES:
            raise ValueError(f"resize_mode must be one of {RESIZE_MODES}, got {resize_mode!r}")
        if label_upsampling not in LABEL_UPSAMPLING:
            raise ValueError(f"label_upsampling must be one of {LABEL_UPSAMPLING}, got {label_upsampling!r}")
        if inference_size is None:
            # the working size the checkpoint recommends, else the one it was trained at
            inference_size = tuple(metadata.get("inference_size", metadata.get("input_size",  # type: ignore[assignment]
                                                                                 DEFAULT_INFERENCE_SIZE)))
        if len(inference_size) != 2 or min(inference_size) < 1:
            raise ValueError(f"inference_size must be (width, height) > 0, got {inference_size}")
        if min_cluster_fraction is not None and not (0 <= min_cluster_fraction < 1):
            raise ValueError(f"min_cluster_fraction must be in [0, 1), got {min_cluster_fraction}")
        if threads is not None:
            if threads < 1:
                raise ValueError(f"threads must be >= 1, got {threads}")
            torch.set_num_threads(int(threads))
        self.inference_size = (int(inference_size[0]), int(inference_size[1]))
        self.metadata = metadata
        self.bf16 = use_bf16(bf16)
        check_network_graph(network_graph, self.bf16)
        self.resize_mode = resize_mode
        self.fill_invalid = bool(fill_invalid)
        self.label_upsampling = label_upsampling
        self.postprocessing = postprocessing
        if table_plane is not None and not isinstance(table_plane, TablePlaneConfig):
            raise ValueError(f"table_plane must be a TablePlaneConfig or None, got {type(table_plane).__name__}")
        self.table_plane = table_plane if table_plane is not None and table_plane.margin_m > 0 else None
        if min_cluster_fraction is not None:
            pixels = self.inference_size[0] * self.inference_size[1]
            clustering = replace(clustering, min_cluster_pixels=int(round(min_cluster_fraction * pixels)))
        self.clustering = clustering
        self.model = model.eval().to(memory_format=torch.channels_last)  # in place: a given module is modified
        # a working size that is not a multiple of the net's 2 ** depth is padded with invalid points at the bottom /
        # right, which costs accuracy near that border (docs/segmentation.md)
        multiple = model.config.multiple
        self.padded = bool(self.inference_size[0] % multiple or self.inference_size[1] % multiple)
        width, height = self.inference_size
        graph, self.network_graph_note = choose_network_graph(  # the note: why 'auto' fell back to eager, if it did
            network_graph, from_checkpoint and not self.bf16, lambda: fuse_for_cpu(self.model, torch.zeros(
                1, model.config.in_channels, height, width).contiguous(memory_format=torch.channels_last)))
        self._net: nn.Module = self.model if graph is None else graph
        self.network_graph_used = "eager" if graph is None else "fused"
        for _ in range(max(int(warmup_runs), 0)):
            self._forward(np.zeros((height, width, 3), dtype=np.float32))

    def _forward(self, xyz_small: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = prepare_input(xyz_small).contiguous(memory_format=torch.channels_last)
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.bf16):
            logits, offsets = self._net(x)
        semantic = logits[0].argmax(dim=0).to(torch.uint8).numpy()
        return semantic, np.ascontiguousarray(offsets[0].permute(1, 2, 0).float().numpy())

    def preprocess(self, xyz: np.ndarray) -> np.ndarray:
        """The input cloud resampled to the working resolution, its holes filled when ``fill_invalid`` is on."""
        small = resize_cloud(check_cloud(xyz), self.inference_size, self.resize_mode)
        return fill_invalid_nearest(small) if self.fill_invalid else small

    def run_network(self, xyz_small: np.ndarray) -> NetworkOutput:
        """Network on a working-resolution cloud ``[h, w, 3]`` (see `NetworkOutput`)."""
        xyz_small = check_cloud(xyz_small)
        semantic, offsets = self._forward(xyz_small)
        foreground = (semantic == OBJECT) & valid_mask(xyz_small)
        return NetworkOutput(xyz_small, semantic, offsets, foreground)

    def instances_from_output(self, output: NetworkOutput, clustering: ClusteringConfig | None = None,
                              postprocessing: PostprocessConfig | None = None) -> tuple[np.ndarray, dict]:
        """Clustering + clean-up at the working resolution: ``(labels [h, w] int32, info)``; info has the cluster
        counts and 'clustering_ms' / 'postprocess_ms'."""
        config = self.clustering if clustering is None else clustering
        post = self.postprocessing if postprocessing is None else postprocessing
        t0 = time.perf_counter()
        labels, info = cluster_with_info(output.xyz, output.foreground, output.offsets, config)
        t1 = time.perf_counter()
        labels = postprocess(labels, post, config.min_cluster_pixels)
        t2 = time.perf_counter()
        return labels, {"num_votes": info.num_votes, "num_seeds": info.num_seeds, "num_modes": info.num_modes,
                        "clustering_ms": (t1 - t0) * 1e3, "postprocess_ms": (t2 - t1) * 1e3}

    def upsample_labels(self, labels_small: np.ndarray, xyz_small: np.ndarray, xyz: np.ndarray,
                        mode: str | None = None) -> np.ndarray:
        """Working-resolution labels -> the input cloud's size (uint16) by ``mode`` (None: ``label_upsampling``)."""
        mode = self.label_upsampling if mode is None else mode
        if mode not in LABEL_UPSAMPLING:
            raise ValueError(f"label upsampling must be one of {LABEL_UPSAMPLING}, got {mode!r}")
        labels_small = labels_small.astype(np.uint16)
        if mode == "depth":
            return upsample_labels_by_depth(labels_small, xyz_small, xyz)
        return resize_labels(labels_small, (xyz.shape[1], xyz.shape[0]))

    def fit_table(self, output: NetworkOutput, config: TablePlaneConfig | None = None) -> Plane | None:
        """The table plane among the working-resolution points the net calls table (None: too few, or no dominant
        plane; see `table_plane.fit_table_plane`)."""
        config = self.table_plane if config is None else config
        if config is None:
            return None
        return fit_table_plane(output.xyz, config, mask=output.semantic == TABLE)

    def remove_table(self, labels: np.ndarray, xyz: np.ndarray, plane: Plane | None, margin_m: float,
                     semantic: np.ndarray | None = None,
                     keep_enclosed: bool = TablePlaneConfig.keep_enclosed) -> np.ndarray:
        """Input-size ``labels`` without the pixels whose point of ``xyz`` lies within ``margin_m`` of ``plane``,
        except (``keep_enclosed``) those their own instance's off-plane pixels enclose (`table_plane.off_table`),
        renumbered 1..K (uint16). ``semantic`` (input size), when given, is set to table there, in place."""
        objects = labels > 0
        keep = off_table(xyz, objects, plane, margin_m, labels if keep_enclosed else None)
        removed = objects & ~keep
        if not removed.any():
            return labels
        out = labels.copy()
        out[removed] = 0
        if semantic is not None:
            semantic[removed] = TABLE
        counts = np.bincount(out.ravel(), minlength=int(labels.max()) + 1)
        if (counts[1:] > 0).all():  # no instance vanished: the numbering stays 1..K
            return out
        return relabel_sequential(out).astype(np.uint16)

    def segment(self, xyz: np.ndarray) -> SegmentationResult:
        """Segment one organised cloud ``[H, W, 3]`` (metres, camera optical frame, NaN invalid)."""
        t0 = time.perf_counter()
        xyz = check_cloud(xyz)
        height, width = xyz.shape[:2]
        small = self.preprocess(xyz)
        t1 = time.perf_counter()
        output = self.run_network(small)
        t2 = time.perf_counter()
        labels_small, info = self.instances_from_output(output)
        t3 = time.perf_counter()
        labels = self.upsample_labels(labels_small, small, xyz)
        semantic = resize_labels(output.semantic, (width, height))
        if self.table_plane is not None:
            semantic = semantic.copy()
            labels = self.remove_table(labels, xyz, self.fit_table(output), self.table_plane.margin_m, semantic,
                                       self.table_plane.keep_enclosed)
        t4 = time.perf_counter()
        num = int(labels.max()) if labels.size else 0
        timings = {"preprocess": (t1 - t0) * 1e3, "network": (t2 - t1) * 1e3, "clustering": info["clustering_ms"],
                   "postprocess": info["postprocess_ms"] + (t4 - t3) * 1e3, "total": (t4 - t0) * 1e3}
        counts = {k: int(info[k]) for k in ("num_votes", "num_seeds", "num_modes")}
        return SegmentationResult(labels, semantic, timings, num, counts)

    @property
    def notes(self) -> list[str]:
        """Warnings about how the segmenter runs (a fused graph that fell back to eager, a padded working size)."""
        out = [self.network_graph_note] if self.network_graph_note else []
        if self.padded:
            width, height = self.inference_size
            out.append(f"inference size {width}x{height} is not a multiple of {self.model.config.multiple}: the "
                       f"network pads it, which costs accuracy at the border (docs/segmentation.md)")
        return out

    @property
    def summary(self) -> str:
        from graspseg_ros.runtime.precision import precision_name

        return (f"{self.inference_size[0]}x{self.inference_size[1]} in {precision_name(self.bf16)}, "
                f"{self.network_graph_used} graph")

    def segment_frame(self, frame: Any) -> SegmentationResult:
        """Segment a `graspseg_ros.perception.frame.Frame` (its depth back-projected with its intrinsics)."""
        return self.segment(frame.cloud())
