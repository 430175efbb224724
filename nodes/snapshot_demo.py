"""`graspseg-demo`: start the sim graph, build a scene, take one capture and write it to a run folder.

This is the main job until the declutter run exists: it exercises the whole foundation (launcher, sim bridge,
interfaces, topic contract) and leaves RGB, depth, ground-truth instances, camera info and object poses on disk.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import cv2
import numpy as np

from graspseg_ros.tasks.declutter.rules import add_scene_arguments


def write_snapshot(out_dir: Path, capture: object) -> dict:
    """Write one capture (graspseg_nodes.capture_client.CaptureMessages) to ``out_dir``; returns the summary."""
    from graspseg_nodes.conversions import pose_arrays
    from graspseg_ros.visualization import colourise_depth, colourise_labels

    out_dir.mkdir(parents=True, exist_ok=True)
    rgb, depth, labels = capture.rgb, capture.depth, capture.instances
    cv2.imwrite(str(out_dir / "rgb.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(out_dir / "depth.png"), cv2.cvtColor(colourise_depth(depth), cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(out_dir / "instances.png"), cv2.cvtColor(colourise_labels(labels), cv2.COLOR_RGB2BGR))
    np.savez_compressed(out_dir / "capture.npz", rgb=rgb, depth=depth, instances=labels,
                        K=capture.intrinsics.matrix())
    position, quaternion = pose_arrays(capture.messages["pose"].pose)
    objects = [{"label": int(o.label), "name": o.name, "source": o.source, "split": o.split, "body_id": int(o.body_id),
                "position": [o.pose.position.x, o.pose.position.y, o.pose.position.z],
                "quaternion_xyzw": [o.pose.orientation.x, o.pose.orientation.y, o.pose.orientation.z,
                                    o.pose.orientation.w]}
               for o in capture.messages["objects"].objects]
    intr = capture.intrinsics
    summary = {
        "stamp": capture.stamp,
        "frame_id": capture.messages["depth"].header.frame_id,
        "intrinsics": {"width": intr.width, "height": intr.height, "fx": intr.fx, "fy": intr.fy, "cx": intr.cx,
                       "cy": intr.cy},
        "camera_pose_world": {"position": position.tolist(), "quaternion_xyzw": quaternion.tolist()},
        "valid_depth_fraction": float(np.isfinite(depth).mean()),
        "objects_in_scene": len(objects),
        "objects_visible": int(len(np.unique(labels[labels > 0]))),
        "objects": objects,
    }
    (out_dir / "snapshot.json").write_text(json.dumps(summary, indent=2))
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_scene_arguments(parser)
    parser.add_argument("--domain-id", type=int, default=int(os.environ.get("GRASPSEG_DEMO_DOMAIN", "57")))
    parser.add_argument("--timeout", type=float, default=180.0, help="seconds before giving up")
    args = parser.parse_args(argv)

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    import rclpy

    from graspseg_nodes.capture_client import SimClient
    from graspseg_ros.launch import GraphProcess

    run_dir = args.out / datetime.now(timezone.utc).strftime("snapshot-%Y%m%d-%H%M%S")
    started = time.monotonic()
    overrides = {"sim_bridge": {"robot": args.robot, "capture_rate_hz": 0.0}}
    with GraphProcess().start("sim", domain_id=args.domain_id, overrides=overrides, log_dir=run_dir / "logs") as graph:
        rclpy.init(domain_id=args.domain_id)
        try:
            node = rclpy.create_node("graspseg_demo")
            client = SimClient(node)
            response = client.reset(scene_type=args.scene, num_objects=args.objects, seed=args.seed,
                                    object_source="mixed", split="train", timeout=args.timeout)
            if not response.success:
                print(f"demo: reset failed: {response.message}", file=sys.stderr)
                return 1
            print(f"demo: {response.message}")
            capture = client.capture(timeout=args.timeout)
            summary = write_snapshot(run_dir, capture)
            node.destroy_node()
        except TimeoutError as exc:
            print(f"demo: {exc}", file=sys.stderr)
            return 1
        finally:
            rclpy.try_shutdown()
        if not graph.is_running():
            print("demo: the sim graph stopped unexpectedly", file=sys.stderr)
            return 1
    print(f"demo: {summary['objects_visible']} of {summary['objects_in_scene']} objects visible, "
          f"{100 * summary['valid_depth_fraction']:.0f} % valid depth, {time.monotonic() - started:.0f} s")
    print(f"demo: snapshot written to {run_dir}/ (rgb.png, depth.png, instances.png, capture.npz, snapshot.json)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
