"""The grasp net run crop by crop with its encoder as a oneDNN-fused graph (``network_graph`` 'fused' / 'auto').

On a 2-core AVX2 CPU without native bf16 this is the fastest way to run both shipped net sizes, and the maps are
identical to the bit to the net's own (the timings: docs/results.md). `PerCropFusedNet` wraps the inference copy of a
`model.GraspNet` (BatchNorm folded, float32, channels-last).
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

from graspseg_ros.runtime.fused_graph import fuse_for_cpu

from graspseg_ros.grasping.model import BinnedGraspNetOutput, GraspNet, GraspNetConfig, GraspNetOutput

class _Encoder(nn.Module):
    def __init__(self, net: GraspNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        return self.net.encode(x)


class PerCropFusedNet(nn.Module):
    """``forward(x [B, C, S, S]) -> GraspNetOutput | BinnedGraspNetOutput`` of ``net`` (other input shapes:
    ``net(x)``, as one batch).

    The encoder (stem, the three downsampling convolutions, the residual blocks) becomes the frozen, fused
    TorchScript graph of `graspseg_ros.runtime.fused_graph.fuse_for_cpu` for one ``[1, C, S, S]`` crop; the decoder
    (transposed convolutions, skips, refinement, heads) runs eagerly, since oneDNN's graph of the transposed
    convolutions is slow. A batch is run one crop at a time, which on a CPU with small caches is faster on its own
    than the batch at once. The graph is built in about a second (trace, freeze and `fused_graph.PROFILING_RUNS`
    calls). ValueError for a net that is not a float32 `GraspNet` (no bf16 autocast) or a side that is not a
    multiple of `model.GraspNetConfig.multiple` (no padding); whatever tracing raises passes through."""

    def __init__(self, net: GraspNet, crop_size: int) -> None:
        super().__init__()
        if not isinstance(net, GraspNet):
            raise ValueError(f"the fused graph needs a GraspNet, got {type(net).__name__}")
        if int(crop_size) != crop_size or crop_size % GraspNetConfig.multiple:
            raise ValueError(f"the fused graph needs a crop side that is a multiple of {GraspNetConfig.multiple} px, "
                             f"got {crop_size}")
        dtypes = {p.dtype for p in net.parameters()}
        if dtypes != {torch.float32}:
            raise ValueError(f"the fused graph runs float32 only, the net has {sorted(map(str, dtypes))}")
        self.net = net.eval()
        self.shape = (net.config.input_channels, int(crop_size), int(crop_size))
        example = torch.zeros(1, *self.shape).contiguous(memory_format=torch.channels_last)
        self.encoder = fuse_for_cpu(_Encoder(self.net), example)

    def forward(self, x: Tensor) -> GraspNetOutput | BinnedGraspNetOutput:
        if x.dim() != 4 or tuple(x.shape[1:]) != self.shape:  # not the graph's crops: the net as it is
            return self.net(x)
        heads = [self.net.decode(*self.encoder(x[i:i + 1])) for i in range(x.shape[0])]
        return self.net.named_output(heads[0] if len(heads) == 1 else torch.cat(heads))
