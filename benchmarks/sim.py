"""`graspseg-bench-sim`: capture rate of the sim and image latency between two nodes (prints figures; not a test).

- capture: renders RGB + depth + instances from the eye-in-hand camera of a settled scene with 20 and 100 objects at
  640x480 and 320x240 (pybullet TinyRenderer on the CPU) and reports the median / p90 time per capture and its rate.
- latency: one process publishes 640x480 rgb8 + 32FC1 image pairs at 30 Hz stamped with the wall clock, this
  process subscribes and measures receive time - stamp, once with the Fast DDS profile shipped in config/ and once
  with Fast DDS's built-in defaults, so the effect of the profile shows.

`write_figures` (the JSON writer of every benchmark) records with the figures how they were made: git commit,
command line, machine and date.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def percentiles(values: list[float]) -> dict[str, float]:
    arr = np.asarray(values, dtype=float)
    return {"median": float(np.median(arr)), "p90": float(np.percentile(arr, 90)), "n": int(arr.size)}


def bench_capture(num_objects: int, size: tuple[int, int], repeats: int, robot: str) -> dict:
    from graspseg_ros.camera_model import CameraIntrinsics
    from sim_bridge.scene import SceneConfig
    from sim_bridge.simulation import CameraMount, SimConfig, Simulation

    scene = SceneConfig(scene_type="packed" if num_objects > 50 else "pile", num_objects=num_objects, seed=1,
                        source="mixed", split="train", settle_time=1.0)
    mount = CameraMount(intrinsics=CameraIntrinsics.realsense_d435(*size))
    started = time.perf_counter()
    with Simulation(SimConfig(robot=robot, scene=scene, eye_in_hand=mount)) as sim:
        setup_s = time.perf_counter() - started
        sim.capture()  # warm-up
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            cap = sim.capture()
            times.append(1e3 * (time.perf_counter() - t0))
        visible = int(len(np.unique(cap.instances)) - 1)
        placed = len(sim.objects)
    stats = percentiles(times)
    return {"objects": num_objects, "placed": placed, "visible": visible, "width": size[0], "height": size[1],
            "capture_ms": stats, "rate_hz": 1e3 / stats["median"], "scene_setup_s": setup_s}


# ----------------------------------------------------------------------------------------------------- latency
def run_publisher(rate: float, count: int, width: int, height: int) -> int:
    """Child process: publish ``count`` rgb8 + 32FC1 pairs at ``rate`` Hz stamped with the wall clock."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    from graspseg_nodes.conversions import header, image_msg

    rclpy.init()
    node = rclpy.create_node("bench_image_publisher")
    qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
    pub_rgb = node.create_publisher(Image, "/bench/color", qos)
    pub_depth = node.create_publisher(Image, "/bench/depth", qos)
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (height, width, 3), dtype=np.uint8)
    depth = rng.uniform(0.3, 1.0, (height, width)).astype(np.float32)
    deadline = time.monotonic() + 20.0
    while pub_rgb.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    period = 1.0 / rate
    next_t = time.monotonic()
    for _ in range(count):
        hdr = header("bench", time.time())
        pub_rgb.publish(image_msg(rgb, "rgb8", hdr))
        pub_depth.publish(image_msg(depth, "32FC1", hdr))
        next_t += period
        time.sleep(max(0.0, next_t - time.monotonic()))
    time.sleep(1.0)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def run_subscriber(count: int, rate: float, best_effort: bool) -> int:
    """Child process: receive the publisher's images, print one JSON line with loss and latency."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    rclpy.init()
    node = rclpy.create_node("bench_image_subscriber")
    latencies: list[float] = []
    depth_count = [0]
    reliability = ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE
    qos = QoSProfile(depth=5, reliability=reliability)

    def on_color(msg: Image) -> None:
        latencies.append(1e3 * (time.time() - (msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)))

    def on_depth(msg: Image) -> None:
        depth_count[0] += 1

    node.create_subscription(Image, "/bench/color", on_color, qos)
    node.create_subscription(Image, "/bench/depth", on_depth, qos)
    deadline = time.monotonic() + count / rate + 25.0
    while len(latencies) < count and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    result = {"sent": count, "received": len(latencies), "received_depth": depth_count[0],
              "loss": 1.0 - len(latencies) / count}
    if latencies:
        result["latency_ms"] = percentiles(latencies)
    print("RESULT " + json.dumps(result), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def bench_latency(profile: str | None, domain_id: int, count: int, rate: float, best_effort: bool) -> dict:
    """Publisher and subscriber in two fresh processes (Fast DDS reads its XML profile once per process)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               OPENBLAS_NUM_THREADS="1")
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    env.pop("ROS_LOCALHOST_ONLY", None)
    if profile is not None:
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = profile
    base = [sys.executable, "-m", "graspseg_benchmarks.sim"]
    sub = subprocess.Popen(base + ["subscriber", "--rate", str(rate), "--count", str(count)]
                           + (["--best-effort"] if best_effort else []), env=env, stdout=subprocess.PIPE, text=True)
    pub = subprocess.Popen(base + ["publisher", "--rate", str(rate), "--count", str(count)], env=env)
    try:
        out, _ = sub.communicate(timeout=count / rate + 60.0)
    finally:
        for proc in (sub, pub):
            if proc.poll() is None:
                proc.terminate()
                proc.wait(10)
    lines = [line for line in out.splitlines() if line.startswith("RESULT ")]
    result = json.loads(lines[-1][len("RESULT "):]) if lines else {"sent": count, "received": 0, "loss": 1.0}
    result.update(profile="shipped config/fastdds_shm.xml" if profile else "Fast DDS defaults",
                  qos="best_effort" if best_effort else "reliable")
    return result


def _git(*args: str) -> str | None:
    """Output of a git command run in this source tree (then in the working directory); None without git."""
    for where in (Path(__file__).resolve().parent, Path.cwd()):
        try:
            done = subprocess.run(["git", "-C", str(where), *args], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            return None
        if done.returncode == 0:
            return done.stdout.strip()
    return None


def run_record() -> dict:
    """How figures were made: the git commit (``dirty``: tracked files differ from it), the command line, the machine
    and the date (UTC)."""
    from graspseg_ros.runtime.precision import cpu_summary

    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no") if commit else None
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)  # set for `python -m MODULE`
    program = ["python", "-m", spec.name] if spec is not None and spec.name != "__main__" else [Path(sys.argv[0]).name]
    return {"git_commit": commit, "dirty": bool(status) if status is not None else None,
            "command": shlex.join(program + sys.argv[1:]),
            "machine": {"cpu": cpu_summary(), "cpus": os.cpu_count(), "platform": platform.platform(),
                        "python": sys.version.split()[0]},
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}


def write_figures(path: Path | None, results: dict) -> None:
    """The figures of a benchmark as indented JSON under ``run`` = `run_record` (nothing when ``path`` is None)."""
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"run": run_record(), **results}, indent=2))
    print(f"figures written to {path}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command")
    pub = sub.add_parser("publisher", help="(internal) the publishing side of the latency benchmark")
    pub.add_argument("--rate", type=float, default=30.0)
    pub.add_argument("--count", type=int, default=300)
    pub.add_argument("--width", type=int, default=640)
    pub.add_argument("--height", type=int, default=480)
    subp = sub.add_parser("subscriber", help="(internal) the receiving side of the latency benchmark")
    subp.add_argument("--rate", type=float, default=30.0)
    subp.add_argument("--count", type=int, default=300)
    subp.add_argument("--best-effort", action="store_true")
    parser.add_argument("--json", type=Path, help="write the figures to this file")
    parser.add_argument("--repeats", type=int, default=10, help="captures timed per configuration")
    parser.add_argument("--robot", default="panda")
    parser.add_argument("--frames", type=int, default=300, help="image pairs sent in the latency benchmark")
    parser.add_argument("--domain-id", type=int, default=88)
    parser.add_argument("--skip-latency", action="store_true")
    args = parser.parse_args(argv)
    if args.command == "publisher":
        return run_publisher(args.rate, args.count, args.width, args.height)
    if args.command == "subscriber":
        return run_subscriber(args.count, args.rate, args.best_effort)
    if not 1 <= args.domain_id <= 232:
        parser.error("--domain-id must be 1..232 (0 is shared with other software)")

    from graspseg_ros.paths import config_dir

    results: dict = {"capture": [], "latency": []}
    for objects in (20, 100):
        for size in ((640, 480), (320, 240)):
            r = bench_capture(objects, size, args.repeats, args.robot)
            results["capture"].append(r)
            print(f"capture {objects:3d} objects ({r['placed']} placed, {r['visible']} visible) "
                  f"{size[0]}x{size[1]}: median {r['capture_ms']['median']:.0f} ms, p90 "
                  f"{r['capture_ms']['p90']:.0f} ms -> {r['rate_hz']:.1f} Hz", flush=True)
    if not args.skip_latency:
        profile = str(config_dir() / "fastdds_shm.xml")
        for prof in (profile, None):
            for best_effort in (False, True):
                r = bench_latency(prof, args.domain_id, args.frames, 30.0, best_effort)
                results["latency"].append(r)
                lat = r.get("latency_ms", {})
                print(f"latency 640x480 rgb8+32FC1 @30 Hz, {r['profile']}, {r['qos']}: received "
                      f"{r['received']}/{r['sent']} (loss {100 * r['loss']:.1f} %), median "
                      f"{lat.get('median', float('nan')):.1f} ms, p90 {lat.get('p90', float('nan')):.1f} ms",
                      flush=True)
    write_figures(args.json, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
