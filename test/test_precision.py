"""The nets' precision setting: bf16 only where the CPU has it natively, unless asked."""
import pytest
import torch

from graspseg_ros.runtime import precision
from graspseg_ros.grasping.net_maps import GraspNetMaps
from graspseg_ros.grasping.model import GraspNet, GraspNetConfig
from graspseg_ros.segmentation.model import SegmentationUNet, UNetConfig
from graspseg_ros.segmentation.segmenter import FastUOISSegmenter


@pytest.mark.parametrize("native", [False, True])
def test_auto_follows_the_cpu(monkeypatch, native):
    monkeypatch.setattr(precision, "native_bf16", lambda: native)
    assert precision.use_bf16("auto") is native
    assert precision.use_bf16(None) is native
    assert precision.use_bf16("bf16") is True and precision.use_bf16(True) is True
    assert precision.use_bf16("fp32") is False and precision.use_bf16(False) is False


def test_unknown_setting_is_a_clear_error():
    with pytest.raises(ValueError, match="precision must be one of"):
        precision.use_bf16("fp16")


def test_native_probe_agrees_with_torch():
    expected = bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())
    assert precision.native_bf16() is expected
    summary = precision.cpu_summary()
    assert ("no native bf16" in summary) is not expected and torch.__version__ in summary


@pytest.mark.parametrize("native", [False, True])
def test_segmenter_and_detector_default_to_auto(monkeypatch, native):
    monkeypatch.setattr(precision, "native_bf16", lambda: native)
    seg = FastUOISSegmenter(SegmentationUNet(UNetConfig(base_channels=4, depth=2, groups=2, max_channels=8)),
                            inference_size=(32, 24), threads=None, warmup_runs=0)
    det = GraspNetMaps(GraspNet(GraspNetConfig(channels=(4, 8, 8, 8), num_residual=1)), crop_size=32, threads=None,
                       warmup_runs=0)
    assert seg.bf16 is native and det.bf16 is native
    assert FastUOISSegmenter(seg.model, inference_size=(32, 24), threads=None, warmup_runs=0, bf16="fp32").bf16 is False
