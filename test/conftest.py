"""Shared fixtures: every ROS test runs in a private domain with discovery kept on loopback."""
from __future__ import annotations

import itertools
import os
import sys
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import pytest

# test helper modules (not tests) beside this file, e.g. grasp_scenes: importable by the tests, which import the
# library from the installed package
sys.path.insert(0, str(Path(__file__).resolve().parent))

# Never domain 0 (other software on these machines uses it). Ids are taken in turn from a pid-dependent start in
# FIRST_DOMAIN..LAST_DOMAIN, wrapping around, and an id some other process already has nodes in is skipped: a CI
# machine may run other ROS graphs at the same time, and their messages on our topic names would be taken for ours.
FIRST_DOMAIN, LAST_DOMAIN = 100, 232
PROBE_S = 1.0
_DOMAINS = itertools.count((os.getpid() % 27) * 5)
_TAKEN: set[int] = set()
# Each id in use is also claimed by an flock on a file in /dev/shm, held until this process exits: two test runs that
# probe the same id at the same moment both find it empty, and only the claim tells the second one it is taken.
_CLAIM_DIR = Path("/dev/shm") if Path("/dev/shm").is_dir() else Path(tempfile.gettempdir())
_CLAIMS: dict[int, Any] = {}


def pytest_configure(config: pytest.Config) -> None:
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    # the test's own client nodes use the same Fast DDS transport profile as the launched nodes
    from graspseg_ros.paths import config_dir

    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(config_dir() / "fastdds_shm.xml"))


def foreign_nodes(domain: int, wait_s: float = PROBE_S) -> list[str]:
    """Names of the nodes some other process runs in ``domain``, watched for ``wait_s`` (empty when it is free)."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        node = rclpy.create_node("graspseg_domain_probe", context=context)
        try:
            deadline = time.monotonic() + wait_s
            while True:
                names = [name for name in node.get_node_names() if name != "graspseg_domain_probe"]
                if names or time.monotonic() >= deadline:
                    return names
                time.sleep(0.05)
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def claim_domain(domain: int) -> bool:
    """Claim ``domain`` for this process until it exits; False when another live process holds the claim."""
    import fcntl

    if domain in _CLAIMS:
        return True
    handle = open(_CLAIM_DIR / f"graspseg_ros_domain_{domain}.lock", "a+")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return False
    _CLAIMS[domain] = handle
    return True


def next_domain_id(offsets: Iterator[int] | None = None) -> int:
    """A domain id this run has not used and no other process on the machine has nodes in. ``offsets`` (from
    FIRST_DOMAIN, wrapping) replaces the run's own sequence; tests of the picker use it."""
    span = LAST_DOMAIN - FIRST_DOMAIN + 1
    offsets = _DOMAINS if offsets is None else offsets
    for _ in range(span):
        domain = FIRST_DOMAIN + next(offsets) % span
        if domain in _TAKEN:
            continue
        _TAKEN.add(domain)
        if not claim_domain(domain):
            print(f"[conftest] ROS domain {domain} skipped: claimed by another test run")
            continue
        busy = foreign_nodes(domain)
        if not busy:
            return domain
        print(f"[conftest] ROS domain {domain} skipped: other nodes already in it ({', '.join(busy[:5])})")
    raise RuntimeError(f"no free ROS domain left in {FIRST_DOMAIN}..{LAST_DOMAIN}")


@pytest.fixture(scope="session")
def domain_picker() -> Any:
    """The picker itself (next_domain_id, foreign_nodes, FIRST_DOMAIN, taken ids), for its own tests."""
    import types

    return types.SimpleNamespace(next_domain_id=next_domain_id, foreign_nodes=foreign_nodes, claim=claim_domain,
                                 claim_dir=_CLAIM_DIR, first=FIRST_DOMAIN, taken=_TAKEN)


@pytest.fixture
def domain_id() -> int:
    """A fresh ROS domain id for one test."""
    return next_domain_id()


@pytest.fixture(scope="module")
def module_domain_id() -> int:
    """A fresh ROS domain id shared by the tests of one module."""
    return next_domain_id()


@dataclass
class RosSession:
    """A launched graph and a client node (with its own context and executor) in the graph's domain."""

    graph: Any
    node: Any
    executor: Any


@contextmanager
def _launched(graph_name: str, domain_id: int, overrides: dict | None = None, log_dir: Any = None,
              node_name: str = "test_client") -> Iterator[RosSession]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from graspseg_ros.launch import GraphProcess

    graph = GraphProcess().start(graph_name, domain_id=domain_id, overrides=overrides, log_dir=log_dir)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node(node_name, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield RosSession(graph, node, executor)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        graph.stop()


@pytest.fixture(scope="session")
def launch_graph():
    """``with launch_graph(name, domain_id, overrides, log_dir) as session:`` starts a graph file of config/ through
    the launcher and gives a client node in the same private domain; everything is stopped on exit."""
    return _launched


@pytest.fixture
def two_boxes_dir(tmp_path: Any) -> Any:
    """A folder of two box URDFs (4 x 6 x 5 cm and 3 x 8 x 4 cm, 100 g): a user's own object set."""
    from sim_bridge.objects import box_urdf

    objects = tmp_path / "objects"
    objects.mkdir()
    for i, size in enumerate(((0.04, 0.06, 0.05), (0.03, 0.08, 0.04))):
        (objects / f"box{i}.urdf").write_text(box_urdf(size, 0.1, f"box{i}"))
    return objects


@pytest.fixture
def one_box_grasp_labels(tmp_path: Any) -> Any:
    """Factory: ``make(out, scenes=2, width=160, height=120, seed=1, antipodal=6, perturbed=2, random=2)`` labels
    scenes of one box (4 x 7 x 5 cm) lying alone on the table with the floating hand, one view each, and returns
    ``out`` (a grasp label set, docs/grasp_labels.md)."""
    from sim_bridge.datasets.grasp_labels import CandidateParams, GraspSceneRandomization, generate
    from sim_bridge.objects import box_urdf

    objects = tmp_path / "one_box_objects"
    objects.mkdir(exist_ok=True)
    (objects / "box.urdf").write_text(box_urdf((0.04, 0.07, 0.05)))

    def make(out: Any, scenes: int = 2, width: int = 160, height: int = 120, seed: int = 1, antipodal: int = 6,
             perturbed: int = 2, random: int = 2) -> Any:
        generate(out, num_scenes=scenes, views_per_scene=1, width=width, height=height, seed=seed, shard_size=1,
                 split="all", source="dir", objects_dir=str(objects), workers=1, progress=False,
                 randomization=GraspSceneRandomization(num_objects=(1, 1), pile_probability=0.0,
                                                       object_scale=(1.0, 1.0), settle_time=0.5),
                 candidates=CandidateParams(antipodal_per_object=antipodal, perturbed_per_object=perturbed,
                                            random_per_object=random))
        return out
    return make


@pytest.fixture
def restore_torch_threads() -> Iterator[None]:
    """Put torch's intra-op thread count back after a test (detectors set it)."""
    import torch

    previous = torch.get_num_threads()
    yield
    torch.set_num_threads(previous)
