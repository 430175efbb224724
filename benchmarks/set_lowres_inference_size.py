"""Set fast_uois_lowres.pt's recommended working size (metadata only; the weights are loaded and saved unchanged)."""
import torch
from graspseg_ros.segmentation.model import load_model, save_model
path = "weights/fast_uois_lowres.pt"
model, meta = load_model(path)
before = {k: v.clone() for k, v in model.state_dict().items()}
meta["inference_size_history"] = [{"inference_size": meta["inference_size"], "note": meta["inference_size_note"]}]
meta["inference_size"] = [192, 144]
meta["inference_size_note"] = (
    "trained at 240x176 (input_size); run at 192x144 by default since 2026-12-17 evening (before: 224x160, see "
    "inference_size_history) to keep the node's whole segmentation within 65 ms per 640x480 frame on a 2-core AVX2 CPU "
    "in float32: 23 % fewer working pixels than 224x160 for about 1 point of F; on 100 validation scenes at 640x480 "
    "(seed 3000) with the node's pipeline, overlap F / boundary F 92.6 / 87.0 at 192x144, 93.6 / 88.5 at 208x160, "
    "93.5 / 88.4 at 224x160 (graspseg-bench-segmentation --split val --seed 3000 --scenes 100 --sizes 640x480 "
    "--inference-size WxH)")
save_model(path, model, metadata=meta)
m2, meta2 = load_model(path)
assert all(torch.equal(before[k], v) for k, v in m2.state_dict().items())
print(meta2["inference_size"])
