"""A float32 CPU inference graph of a torch module for one fixed input shape, with oneDNN Graph fusion.

`fuse_for_cpu` traces a module, freezes the trace and lets TorchScript's oneDNN Graph pass fuse its operator chains
(convolution, GroupNorm, ReLU, concatenation). It is not a general speed-up: oneDNN's graph of transposed
convolutions is slower than eager, so the grasp detector fuses only its encoder (`graspseg_ros.grasping.net_graph`);
what it gains: docs/segmentation.md, docs/results.md. ``torch.jit.enable_onednn_fusion(True)`` is a process-wide
switch of TorchScript; nothing else here uses TorchScript.
"""
from __future__ import annotations

import warnings
from typing import Callable

import torch
from torch import nn

PROFILING_RUNS = 3  # calls after which the fused partitions are compiled and in use (2 profiling, 1 spare)
NETWORK_GRAPHS = ("auto", "fused", "eager")  # a net's ``network_graph`` setting (the segmenter, the grasp detector)


def check_network_graph(network_graph: str, bf16: bool) -> None:
    """ValueError for an unknown ``network_graph`` and for 'fused' with bf16 inference (the graph is float32 only)."""
    if network_graph not in NETWORK_GRAPHS:
        raise ValueError(f"network_graph must be one of {NETWORK_GRAPHS}, got {network_graph!r}")
    if network_graph == "fused" and bf16:
        raise ValueError("network_graph 'fused' runs float32 only; use bf16=False or network_graph 'eager'/'auto'")


def choose_network_graph(network_graph: str, eligible: bool, build: Callable[[], nn.Module]
                         ) -> tuple[nn.Module | None, str]:
    """The module ``build`` makes (a fused graph) where ``network_graph`` asks for one: always for 'fused' (whatever
    ``build`` raises passes through), for 'auto' when ``eligible`` (the caller's rule, e.g. float32 weights from a
    checkpoint); never for 'eager'. Returns (that module or None: run eagerly, a note on why 'auto' fell back when
    ``build`` failed, else '')."""
    if network_graph == "eager" or (network_graph == "auto" and not eligible):
        return None, ""
    try:
        return build(), ""
    except Exception as exc:  # any tracing failure: the eager module computes the same, only slower
        if network_graph == "fused":
            raise
        return None, f"fused graph unavailable ({type(exc).__name__}: {exc}); running eagerly"


def fuse_for_cpu(module: nn.Module, example: torch.Tensor) -> torch.jit.ScriptModule:
    """The frozen, oneDNN-fused trace of ``module`` (put in eval mode) for inputs shaped like ``example``, warmed up
    with `PROFILING_RUNS` calls on ``example``. Whatever tracing raises (a module that cannot be traced) passes
    through.

    The result computes the same function as the module (float32 rounding aside) for inputs of the example's shape.
    Limits, all checked by the callers: float32 only (no autocast), one input shape (tracing records the
    shape-dependent branches, e.g. the U-Net's padding, for that shape), a module that will not change afterwards
    (the weights are copied in; a module still being trained must run eagerly). ``torch.jit.trace`` / ``freeze``
    are deprecated in the pinned torch (in favour of ``torch.compile``, which needs a C++ compiler and a long
    start-up) but work; their deprecation warnings are silenced here.
    """
    if example.dtype != torch.float32:
        raise ValueError(f"the fused graph runs float32 only, got an example of {example.dtype}")
    module = module.eval()
    torch.jit.enable_onednn_fusion(True)
    with warnings.catch_warnings():
        # deprecation notices of the pinned torch, and the tracer's note that shape-dependent branches are fixed
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        with torch.no_grad():
            graph = torch.jit.freeze(torch.jit.trace(module, example))
            for _ in range(PROFILING_RUNS):
                graph(example)
    return graph
