"""What the 2026-12-18 changes to the rectangle metric and to `mask_geometry` do to top-1 on one label set (kept
script; docs/benchmarks.md, "2026-12-18: denser held-out labels").

Variants, each scored with `graspseg_ros.grasping.evaluation.rectangle_accuracy` on ``--labels``:

* ``own width``: predictions compared at their own width (the object's), as the metric did before;
* ``jaw opening``: widened to the opening the labels would have used (the metric from 2026-12-18);
* each for the grasp net, `mask_geometry` with the top band off and on, and both `mask_geometry` variants with the
  clearance-checked grasp first (`evaluation.CheckedFirst`, the grasp_detection node's settings of
  config/grasping.yaml for the checked detector).

    .venv/bin/python benchmarks/rectangle_metric_check.py --labels data/grasps/test_densest [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--labels", type=Path, required=True, help="labelled held-out views (docs/grasp_labels.md)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)

    from graspseg_ros.grasping.evaluation import CheckedFirst, label_consistency, rectangle_accuracy
    from graspseg_ros.grasping.methods import detector_settings, make_instance_detector
    from graspseg_ros.paths import configured_parameters

    node = configured_parameters("grasping.yaml", "grasp_detection")
    node.update(threads=args.threads, precision="fp32")
    net = make_instance_detector("net", threads=args.threads, bf16="fp32", warmup_runs=1)
    detectors = {"net": net}
    for band in (0.0, float(node["top_band"])):
        name = f"mask_geometry, top band {100 * band:g} cm"
        plain = make_instance_detector("mask_geometry", top_band_m=band)
        checked = make_instance_detector("mask_geometry", **detector_settings(dict(node, top_band=band)))
        detectors[name] = plain
        detectors[name + ", checked first"] = CheckedFirst(checked, plain)
    results = {"labels": str(args.labels), "label_consistency": label_consistency(args.labels).to_dict(),
               "variants": {}}
    print(f"labels {args.labels}: {results['label_consistency']}", flush=True)
    for name, detector in detectors.items():
        for scoring, opening in (("own width", None), ("jaw opening", "labels")):
            kwargs = {} if opening else {"jaw_opening": None}
            r = rectangle_accuracy(detector, args.labels, **kwargs).to_dict()
            results["variants"][f"{name} | {scoring}"] = r
            print(f"{name:48s} {scoring:12s} top-1 {100 * r['top1']:5.1f} %  top-5 {100 * r['top5']:5.1f} %  "
                  f"in view {100 * r['in_view_top1']:5.1f} % ({r['in_view_objects']})  isolated "
                  f"{100 * r['isolated_top1']:5.1f} % ({r['isolated_objects']})", flush=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
