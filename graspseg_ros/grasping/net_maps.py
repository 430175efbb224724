"""The grasp net as a map predictor of the detector (method ``net``): crops -> quality, angle and width maps.

The net input of a crop is its depth minus the crop's valid median (`model.prepare_depth_input`), plus the context
channels for a net that has them (`context`). Threads: start processes on a shared machine with
``OMP_WAIT_POLICY=PASSIVE`` (see `graspseg_ros.segmentation.segmenter`).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import nn

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.grasping.context import context_tensor
from graspseg_ros.grasping.crops import Crop, CropWindow
from graspseg_ros.grasping.flip_average import check_flips, flipped_batch, merge_flipped
from graspseg_ros.grasping.grasp_maps import GraspMaps
from graspseg_ros.grasping.model import GraspNet, inference_copy, load_model, prepare_depth_input, valid_median
from graspseg_ros.grasping.net_graph import PerCropFusedNet
from graspseg_ros.runtime.fused_graph import check_network_graph, choose_network_graph
from graspseg_ros.runtime.precision import precision_name, use_bf16


class GraspNetMaps:
    """The net's maps of a batch of crops.

    The net runs with BatchNorm folded and channels-last, bf16 weights where the CPU has native bf16
    (`graspseg_ros.runtime.precision`; see `model.inference_copy`), quality = sigmoid of the quality logits. In
    float32 a net from a checkpoint runs crop by crop with a oneDNN-fused encoder (`net_graph`; the maps are the
    same). With ``test_time_flips`` 2 or 4 the net also sees each crop mirrored, and the maps are averaged back
    (`flip_average`; 2x / 4x the net's cost).

    model_or_path: a `GraspNet`, a checkpoint path (`model.load_model`) or any module returning the four maps
    (quality logits, cos 2θ, sin 2θ, width / max_width_px; then ``max_width_px`` must be given). crop_size: the net
    input's side (px). threads: torch intra-op threads to set (None: leave). bf16: True / 'bf16', False / 'fp32', or
    'auto' / None = only where the CPU has native bf16. label_open_margin_m: how much wider than the contact width
    the jaw openings of the net's labels were (None: the checkpoint metadata's ``label_open_margin_m``, else 0); the
    detector subtracts it at the TCP depth, so that a grasp's width is the contact width, as `mask_geometry` gives it
    and the pick planner and the mask matching expect. test_time_flips: 1, 2 or 4 (`flip_average`). network_graph:
    'auto', 'fused' or 'eager' (`net_graph`); ``network_graph_used`` says which one runs.
    """

    name = "net"
    constant_angle = False  # the angle maps vary over the crop: the peak search smooths them
    scene = True  # runs on scene crops (no instance mask) too

    def __init__(self, model_or_path: str | Path | nn.Module, crop_size: int = 224, threads: int | None = 2,
                 bf16: bool | str | None = "auto", *, max_width_px: float | None = None, warmup_runs: int = 1,
                 label_open_margin_m: float | None = None, test_time_flips: int = 1,
                 network_graph: str = "auto") -> None:
        self.metadata: dict = {}
        self.test_time_flips = check_flips(test_time_flips)
        from_checkpoint = isinstance(model_or_path, (str, Path))
        self.source = Path(model_or_path).name if from_checkpoint else "a net in memory"
        if isinstance(model_or_path, (str, Path)):
            model_or_path, self.metadata = load_model(model_or_path)
        if not isinstance(model_or_path, nn.Module):
            raise ValueError(f"model_or_path must be a GraspNet, a module or a checkpoint path, got "
                             f"{type(model_or_path).__name__}")
        if int(crop_size) != crop_size or crop_size < 8:
            raise ValueError(f"crop_size must be an int >= 8 px, got {crop_size}")
        if threads is not None:
            if threads < 1:
                raise ValueError(f"threads must be >= 1, got {threads}")
            torch.set_num_threads(int(threads))
        self.model = model_or_path.eval()
        self.bf16 = use_bf16(bf16)
        config = getattr(self.model, "config", None)
        self.rgb_input = int(getattr(config, "in_channels", 1)) == 4
        self.context_channels = int(getattr(config, "context_channels", 0))
        if isinstance(self.model, GraspNet):
            self.in_channels = self.model.config.input_channels
            self.max_width_px = float(self.model.config.max_width_px if max_width_px is None else max_width_px)
            self._net: nn.Module = inference_copy(self.model, torch.bfloat16 if self.bf16 else torch.float32)
            self._cast = torch.bfloat16 if self.bf16 else torch.float32
            self._autocast = False
        else:
            if max_width_px is None:
                raise ValueError("max_width_px must be given for a model that is not a GraspNet")
            self.in_channels = int(getattr(config, "in_channels", 1)) + self.context_channels
            self.max_width_px = float(max_width_px)
            self._net, self._cast, self._autocast = self.model, torch.float32, self.bf16
        self.crop_size = int(crop_size)
        self._use_network_graph(network_graph, from_checkpoint)
        if label_open_margin_m is None:  # a property of the weights: what their labels' widths meant
            label_open_margin_m = float(self.metadata.get("label_open_margin_m", 0.0))
        if not (math.isfinite(label_open_margin_m) and label_open_margin_m >= 0):
            raise ValueError(f"label_open_margin_m must be >= 0 m, got {label_open_margin_m}")
        self.label_open_margin_m = float(label_open_margin_m)
        for _ in range(max(int(warmup_runs), 0)):
            self.run_network(torch.zeros(1, self.in_channels, self.crop_size, self.crop_size))

    def _use_network_graph(self, network_graph: str, from_checkpoint: bool) -> None:
        """'fused': the net crop by crop with a fused encoder (`net_graph.PerCropFusedNet`; ValueError where it cannot
        be); 'auto': that for weights loaded from a checkpoint in float32, else (or where it cannot be built) the
        batch at once; 'eager': the batch at once (`fused_graph.choose_network_graph`). Sets ``network_graph_used``
        and ``network_graph_note`` (why 'auto' runs eagerly for a checkpoint, if it does)."""
        check_network_graph(network_graph, self.bf16)
        graph, self.network_graph_note = choose_network_graph(
            network_graph, from_checkpoint and not self.bf16,
            lambda: PerCropFusedNet(self._net, self.crop_size))  # type: ignore[arg-type]
        if network_graph == "auto" and from_checkpoint and self.bf16:
            self.network_graph_note = "bf16 inference: the fused graph runs float32 only; running the batch eagerly"
        if graph is not None:
            self._net = graph
        self.network_graph_used = "eager" if graph is None else "fused"

    @property
    def neighbours(self) -> bool:
        """Whether the crops must hold the other instances' depth (a net with context channels)."""
        return bool(self.context_channels)

    @property
    def notes(self) -> list[str]:
        return [self.network_graph_note] if self.network_graph_note else []

    @property
    def summary(self) -> str:
        return f"{self.source}, {precision_name(self.bf16)}, {self.network_graph_used} graph"

    def run_network(self, batch: torch.Tensor) -> list[GraspMaps]:
        """Net on a normalised batch ``[B, C, S, S]``: one `grasp_maps.GraspMaps` per crop (quality in [0, 1],
        width / ``max_width_px``)."""
        flips = self.test_time_flips
        x = (flipped_batch(batch, flips) if flips > 1 else batch).to(self._cast)
        x = x.contiguous(memory_format=torch.channels_last)
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=self._autocast):
            out = self._net(x)
        if flips > 1:
            maps = merge_flipped(*out[:4], flips, angle_logits=getattr(out, "angle_logits", None))
        else:
            maps = (torch.sigmoid(out[0].float())[:, 0], *(t.float()[:, 0] for t in out[1:4]))
        quality, cos2, sin2, width = (t.numpy() for t in maps)
        return [GraspMaps(quality[i], cos2[i], sin2[i], width[i], self.max_width_px) for i in range(len(quality))]

    def prepare(self, crops: Sequence[Crop]) -> torch.Tensor:
        """The normalised net input ``[B, C, S, S]`` of the crops."""
        if not self.context_channels:
            return torch.cat([prepare_depth_input(c.depth, c.rgb) for c in crops], dim=0)
        inputs = []
        for c in crops:
            median = valid_median(c.depth)  # once for both the depth and the neighbours channel
            inputs.append(torch.cat([prepare_depth_input(c.depth, c.rgb, median),
                                     context_tensor(c.depth, c.neighbours, c.unseen, median)], dim=1))
        return torch.cat(inputs, dim=0)

    def predict(self, crops: Sequence[Crop], prepared: torch.Tensor, intrinsics: CameraIntrinsics) -> list[GraspMaps]:
        """`run_network` on the prepared batch."""
        return self.run_network(prepared)

    def quality_map(self, depth_crop_m: np.ndarray) -> np.ndarray:
        """The net's quality map ``[S, S]`` (0..1) of one depth crop already at ``crop_size`` (m; NaN / <= 0
        invalid), built as in scene mode: a context net's two context channels are 0. For callers that want the
        map itself (MCIGP's Q-MVA in the monozone node). ValueError for a crop of another size, or for an RGB-D net
        (it needs the colour crop)."""
        d = np.asarray(depth_crop_m, np.float32)
        if d.shape != (self.crop_size, self.crop_size):
            raise ValueError(f"the depth crop must be {self.crop_size} x {self.crop_size}, got shape {d.shape}")
        if self.rgb_input:
            raise ValueError("an RGB-D grasp net needs the colour crop; quality_map takes depth only")
        crop = Crop(CropWindow(0, 0, self.crop_size, self.crop_size), d, None, None)
        return self.run_network(self.prepare([crop]))[0].quality
