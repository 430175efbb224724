"""Tests of graspseg_ros.launch (graph validation, overrides, command lines, CLI, supervision, Fast DDS profile).

The fast tests call the library and `main()` in-process. The `integration` tests start processes: fixture
scripts under test/fixtures/ (absolute paths, so no installation is needed) and the CLI as
`python -m graspseg_ros.launch` from the repo root with PYTHONPATH pointing at it.
"""
from __future__ import annotations

import io
import json
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from graspseg_ros.launch import (
    Graph,
    GraphError,
    GraphProcess,
    NodeSpec,
    apply_overrides,
    check_domain_id,
    default_domain_id,
    fastdds_profile,
    graph_from_dict,
    inline_params_yaml,
    load_graph,
    main,
    node_environment,
    parse_override,
    plan_graph,
    resolve_command,
    resolve_graph_path,
)

REPO = Path(__file__).resolve().parents[1]
FIXTURES = REPO / "test" / "fixtures"
DUMMY = str(FIXTURES / "launcher_dummy_node.py")
IMAGE_PUB = str(FIXTURES / "launcher_image_pub.py")
IMAGE_SUB = str(FIXTURES / "launcher_image_sub.py")
PARAM_PROBE = str(FIXTURES / "launcher_param_probe.py")
TEST_DOMAIN = 201  # used only by the stdlib dummy nodes (no DDS traffic)


# ----------------------------------------------------------------------------- helpers


def _cli_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH", "")) if p)
    env.pop("ROS_DOMAIN_ID", None)
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    env["NO_COLOR"] = "1"
    return env


def _write_graph(tmp_path: Path, data: dict, name: str = "graph.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def _dummy(name: str, *args: object, **extra: object) -> dict:
    return {"name": name, "executable": DUMMY, "args": [str(a) for a in args], **extra}


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "graspseg_ros.launch", *args]


def _run_cli(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(_cli(*args), cwd=REPO, env=_cli_env(), capture_output=True, text=True, timeout=timeout)


class _LiveLauncher:
    """A launcher subprocess whose stdout and stderr lines are collected by threads."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen(
            _cli(*args), cwd=REPO, env=_cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self.lines: list[str] = []
        self._queue: queue.Queue[str] = queue.Queue()
        self._stderr_lines: list[str] = []
        self._threads = [
            threading.Thread(target=self._read_stdout, daemon=True),
            threading.Thread(target=self._read_stderr, daemon=True),
        ]
        for thread in self._threads:
            thread.start()

    def _read_stdout(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._queue.put(line.rstrip("\n"))

    def _read_stderr(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self._stderr_lines.append(line)

    @property
    def stderr(self) -> str:
        return "".join(self._stderr_lines)

    def wait_for(self, pattern: str, timeout: float = 15.0) -> str:
        """First stdout line matching `pattern` (waiting up to `timeout` s for it)."""
        regex = re.compile(pattern)
        for line in self.lines:
            if regex.search(line):
                return line
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.proc.kill()
                raise AssertionError(f"no line matching {pattern!r}; got {self.lines}; stderr {self.stderr}")
            try:
                line = self._queue.get(timeout=remaining)
            except queue.Empty:
                continue
            self.lines.append(line)
            if regex.search(line):
                return line

    def finish(self, timeout: float = 20.0) -> int:
        """Wait for the launcher to exit; collect the rest of its output; its exit code."""
        try:
            self.proc.wait(timeout=timeout)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
        for thread in self._threads:
            thread.join(timeout=5)
        while not self._queue.empty():
            self.lines.append(self._queue.get())
        return self.proc.returncode


def _main(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of `graspseg-launch ARGS` run in this process."""
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f"/proc/{pid}/stat", encoding="utf-8") as stat:
            return stat.read().split(") ", 1)[1][0] != "Z"
    except OSError:
        return False


def _pids(text: str) -> dict[str, int]:
    """{name: pid} from `dummy start pid=P name=N` lines."""
    return {m.group(2): int(m.group(1)) for m in re.finditer(r"dummy start pid=(\d+) name=(\w+)", text)}


# ----------------------------------------------------------------------------- validation


def test_unknown_keys_are_rejected_with_their_name() -> None:
    with pytest.raises(GraphError, match=r"nodes\[0\] \(a\): unknown key 'respwan' \(did you mean 'respawn'\?\)"):
        graph_from_dict({"nodes": [{"name": "a", "executable": "x", "respwan": True}]})
    with pytest.raises(GraphError, match=r"unknown key 'node' \(did you mean 'nodes'\?\)"):
        graph_from_dict({"node": [{"name": "a", "executable": "x"}]})


def test_bad_node_definitions_are_rejected() -> None:
    with pytest.raises(GraphError, match="exactly one of 'executable'"):
        graph_from_dict({"nodes": [{"name": "a"}]})
    with pytest.raises(GraphError, match="exactly one of 'executable'"):
        graph_from_dict({"nodes": [{"name": "a", "executable": "x", "module": "json.tool"}]})
    with pytest.raises(GraphError, match=r"nodes\[0\] \(a\): 'required' must be true or false"):
        graph_from_dict({"nodes": [{"name": "a", "executable": "x", "required": "yes"}]})
    with pytest.raises(GraphError, match="ROS_DOMAIN_ID cannot be set"):
        graph_from_dict({"env": {"ROS_DOMAIN_ID": 5}, "nodes": [{"name": "a", "executable": "x"}]})
    with pytest.raises(GraphError, match="used twice"):
        graph_from_dict({"nodes": [{"name": "a", "executable": "x"}, {"name": "a", "executable": "y"}]})
    with pytest.raises(GraphError, match="'name' must be a ROS node name"):
        graph_from_dict({"nodes": [{"name": "9lives", "executable": "x"}]})
    with pytest.raises(GraphError, match="'nodes' must be a non-empty list"):
        graph_from_dict({"env": {}})


def test_missing_executable_is_a_clear_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    graph = graph_from_dict({"nodes": [{"name": "a", "executable": "no_such_graspseg_exe"}]})
    with pytest.raises(GraphError, match="'no_such_graspseg_exe' not found"):
        plan_graph(graph, TEST_DOMAIN, tmp_path)
    graph = graph_from_dict({"nodes": [{"name": "a", "executable": "/nonexistent/bin/node"}]})
    with pytest.raises(GraphError, match="no such file"):
        plan_graph(graph, TEST_DOMAIN, tmp_path)
    graph = graph_from_dict({"nodes": [{"name": "a", "executable": DUMMY, "params": ["missing.yaml"]}]})
    with pytest.raises(GraphError, match="params file 'missing.yaml' not found"):
        plan_graph(graph, TEST_DOMAIN, tmp_path)
    path = _write_graph(tmp_path, {"nodes": [{"name": "a", "executable": "no_such_graspseg_exe"}]})
    code, _, err = _main(capsys, str(path), "--domain-id", str(TEST_DOMAIN), "--config-dir", str(tmp_path))
    assert code == 2
    assert "no_such_graspseg_exe" in err and "not found" in err


def test_graph_names_resolve_in_config_dir(tmp_path: Path) -> None:
    (tmp_path / "graph_sim.yaml").write_text("nodes: [{name: a, executable: x}]\n")
    (tmp_path / "demo.yaml").write_text("nodes: [{name: b, executable: y}]\n")
    assert resolve_graph_path("sim", tmp_path) == tmp_path / "graph_sim.yaml"
    assert resolve_graph_path("demo", tmp_path) == tmp_path / "demo.yaml"
    assert load_graph(resolve_graph_path("demo", tmp_path)).nodes[0].name == "b"
    with pytest.raises(GraphError, match="graph 'nothing' not found"):
        resolve_graph_path("nothing", tmp_path)


def test_domain_id_must_be_private_and_valid(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    for bad in (0, 233, -1, "x"):
        with pytest.raises(ValueError):
            check_domain_id(bad)
    assert check_domain_id(1) == 1 and check_domain_id("232") == 232
    assert default_domain_id({}) == 42
    assert default_domain_id({"ROS_DOMAIN_ID": "17"}) == 17
    with pytest.raises(ValueError, match="ROS_DOMAIN_ID='0'"):
        default_domain_id({"ROS_DOMAIN_ID": "0"})
    path = _write_graph(tmp_path, {"nodes": [_dummy("a")]})
    code, _, err = _main(capsys, str(path), "--domain-id", "0", "--dry-run")
    assert code == 2 and "domain id 0 is refused" in err
    monkeypatch.setenv("ROS_DOMAIN_ID", "0")
    code, _, err = _main(capsys, str(path), "--dry-run")
    assert code == 2 and "domain id 0 is refused" in err


def test_overrides_parse_as_yaml() -> None:
    assert parse_override("det.threshold=0.5") == ("det", "threshold", 0.5)
    assert parse_override("det.camera.size=[640, 480]") == ("det", "camera.size", [640, 480])
    assert parse_override("det.name=abc") == ("det", "name", "abc")
    with pytest.raises(ValueError, match="NODE.PARAM=VALUE"):
        parse_override("threshold=0.5")
    graph = graph_from_dict({"nodes": [{"name": "det", "executable": "x", "parameters": {"gui": False}}]})
    changed = apply_overrides(graph, ["det.gui=true"])
    assert changed.node("det").parameters == {"gui": True}
    assert graph.node("det").parameters == {"gui": False}  # the original is untouched
    with pytest.raises(ValueError, match="no node 'other'"):
        apply_overrides(graph, {"other": {"x": 1}})


def test_dotted_override_sets_a_flat_parameter_after_the_nested_one() -> None:
    """`--set NODE.a.b=V` names parameter `a.b`; in the inline params file it comes after the graph's nested
    `a: {b: ...}`, and ROS takes the last definition (the integration test below checks that on a node)."""
    assert parse_override("grasp_detection.grasp_detection.method=net") == (
        "grasp_detection", "grasp_detection.method", "net"
    )
    graph = graph_from_dict({"nodes": [{"name": "grasp_detection", "executable": "x", "parameters": {
        "grasp_detection": {"method": "geometric", "threshold_m": 0.3}}}]})
    changed = apply_overrides(graph, ["grasp_detection.grasp_detection.method=net"]).node("grasp_detection")
    assert changed.parameters == {
        "grasp_detection": {"method": "geometric", "threshold_m": 0.3}, "grasp_detection.method": "net"
    }
    text = inline_params_yaml(changed.parameters)
    assert text.index("grasp_detection.method: net") > text.index("method: geometric")


# ----------------------------------------------------------------------------- resolution, env


def test_config_dir_lookup_order(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from graspseg_ros import paths

    monkeypatch.setenv("GRASPSEG_CONFIG_DIR", str(tmp_path / "override"))
    assert paths.config_dir() == tmp_path / "override"  # returned even if missing
    monkeypatch.delenv("GRASPSEG_CONFIG_DIR")
    monkeypatch.setattr(sys, "prefix", str(tmp_path / "venv"))
    ament = tmp_path / "ament" / "share" / "graspseg_ros" / "config"
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join([str(tmp_path / "empty"), str(tmp_path / "ament")]))
    assert paths.config_dir() == paths.source_config_dir()  # nothing installed: the source tree
    ament.mkdir(parents=True)
    assert paths.config_dir() == ament
    pip_share = tmp_path / "venv" / "share" / "graspseg_ros" / "config"
    pip_share.mkdir(parents=True)
    assert paths.config_dir() == pip_share



@pytest.mark.integration
def test_console_script_command_runs_the_entry_point(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    argv = resolve_command(NodeSpec(name="n", executable="pytest"))
    result = subprocess.run([*argv, "--version"], capture_output=True, text=True, timeout=30)
    assert result.returncode == 0 and "pytest" in result.stdout + result.stderr


def test_executable_resolution_order(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    node = NodeSpec(name="n", executable="pytest")
    argv = resolve_command(node)  # (3) console_scripts entry point, run by this interpreter
    assert argv[:2] == [sys.executable, "-c"] and "sys.argv[0] = 'pytest'" in argv[2]
    lib = tmp_path / "lib" / "graspseg_ros"
    lib.mkdir(parents=True)
    script = lib / "pytest"
    script.write_text("#!/bin/sh\necho ament\n")
    script.chmod(0o755)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path))
    assert resolve_command(node) == [str(script)]  # (2) colcon's lib/<pkg>/<exe> wins
    assert resolve_command(NodeSpec(name="n", executable="true")) == [shutil.which("true")]  # (4) PATH
    assert resolve_command(NodeSpec(name="n", executable=DUMMY)) == [sys.executable, DUMMY]  # (1)
    assert resolve_command(NodeSpec(name="n", module="json.tool")) == [sys.executable, "-m", "json.tool"]
    relative = NodeSpec(name="n", executable="fixtures/launcher_dummy_node.py")
    assert resolve_command(relative, REPO / "test") == [sys.executable, DUMMY]  # relative to the graph file


def test_node_environment() -> None:
    graph = Graph(nodes=[], env={"GRAPH_ONLY": "g", "DROP_ME": None})
    node = NodeSpec(name="n", executable="x", env={"NODE_ONLY": "n"})
    profile = Path("/some/profile.xml")
    base = {"ROS_LOCALHOST_ONLY": "1", "DROP_ME": "x", "OPENBLAS_NUM_THREADS": "4", "ROS_DOMAIN_ID": "0"}
    env = node_environment(graph, node, 77, profile, base)
    assert "ROS_LOCALHOST_ONLY" not in env and "DROP_ME" not in env
    assert env["ROS_DOMAIN_ID"] == "77"
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert env["RMW_IMPLEMENTATION"] == "rmw_fastrtps_cpp"
    assert env["PYTHONUNBUFFERED"] == "1"
    assert env["OPENBLAS_NUM_THREADS"] == "4"  # kept when already set
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(profile)
    assert env["GRAPH_ONLY"] == "g" and env["NODE_ONLY"] == "n"
    assert node_environment(graph, node, 77, profile, {})["OPENBLAS_NUM_THREADS"] == "1"
    own = NodeSpec(name="n", executable="x", env={"FASTRTPS_DEFAULT_PROFILES_FILE": "/mine.xml"})
    assert node_environment(graph, own, 77, profile, {})["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/mine.xml"
    kept = node_environment(graph, node, 77, profile, {"FASTRTPS_DEFAULT_PROFILES_FILE": "/env.xml"})
    assert kept["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/env.xml"
    assert fastdds_profile(REPO / "config") == (REPO / "config" / "fastdds_shm.xml").resolve()


def test_dry_run_prints_command_env_and_params(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("FASTRTPS_DEFAULT_PROFILES_FILE", raising=False)
    (tmp_path / "sim.yaml").write_text("/**:\n  ros__parameters:\n    rate: 30\n")
    path = _write_graph(tmp_path, {
        "env": {"GRAPH_VAR": "g"},
        "nodes": [
            _dummy("cam", "--lines", 3, params=["sim.yaml"], parameters={"gui": False},
                   remap={"/camera/depth/image_raw": "/my/depth"}, env={"NODE_VAR": "n"}),
            {"name": "tool", "module": "json.tool"},
        ],
    })
    code, out, err = _main(
        capsys, str(path), "--domain-id", "77", "--config-dir", str(tmp_path), "--set", "cam.gui=true", "--dry-run"
    )
    assert code == 0, err
    assert "-r /camera/depth/image_raw:=/my/depth" in out
    assert "-r __node:=cam" in out and "-r __node:=tool" in out
    assert f"--params-file {tmp_path / 'sim.yaml'}" in out
    assert "gui: true" in out  # the --set override, in the inline params file
    assert "ros__parameters" in out
    assert "env: ROS_DOMAIN_ID=77" in out and "env: GRAPH_VAR=g" in out and "env: NODE_VAR=n" in out
    assert "env: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST" in out
    assert re.search(r"^  env: FASTRTPS_DEFAULT_PROFILES_FILE=/\S+/fastdds_shm\.xml$", out, re.M)
    assert f"{sys.executable} -m json.tool" in out
    assert "dummy start" not in out  # nothing was started


def test_console_script_entry_point_is_the_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """setup.py's `graspseg-launch` target imports and behaves as the command line."""
    import importlib

    target = re.search(r"graspseg-launch\s*=\s*([\w.]+):(\w+)", (REPO / "setup.py").read_text()).groups()
    entry = getattr(importlib.import_module(target[0]), target[1])
    path = _write_graph(tmp_path, {"nodes": [_dummy("a")]})
    assert entry([str(path), "--domain-id", "5", "--dry-run"]) == 0
    assert "ROS_DOMAIN_ID=5" in capsys.readouterr().out


# ----------------------------------------------------------------------------- supervision (CLI)


@pytest.mark.integration
def test_required_node_failure_stops_graph(tmp_path: Path) -> None:
    path = _write_graph(tmp_path, {"nodes": [
        _dummy("steady"),
        _dummy("fragile", "--exit-code", 3, "--after", 0.3, required=True),
    ]})
    result = _run_cli(str(path), "--domain-id", str(TEST_DOMAIN))
    assert result.returncode == 1
    assert re.search(r"required node fragile failed \(exit code 3\)", result.stderr), result.stderr
    assert "[steady] got SIGINT" in result.stdout
    pids = _pids(result.stdout)
    assert set(pids) == {"steady", "fragile"}
    assert not any(_pid_alive(pid) for pid in pids.values())


@pytest.mark.integration
def test_ends_graph_node_ends_the_graph_normally_or_as_a_failure(tmp_path: Path) -> None:
    ok = _write_graph(tmp_path, {"nodes": [
        _dummy("steady"),
        _dummy("task", "--exit-code", 0, "--after", 0.3, ends_graph=True),
    ]})
    result = _run_cli(str(ok), "--domain-id", str(TEST_DOMAIN))
    assert result.returncode == 0, result.stderr
    assert "task finished (exit code 0); ending the graph" in result.stderr
    assert "[steady] got SIGINT" in result.stdout
    assert not any(_pid_alive(pid) for pid in _pids(result.stdout).values())
    bad = _write_graph(tmp_path, {"nodes": [
        _dummy("steady"),
        _dummy("task", "--exit-code", 4, "--after", 0.3, ends_graph=True),
    ]}, name="bad.yaml")
    result = _run_cli(str(bad), "--domain-id", str(TEST_DOMAIN))
    assert result.returncode == 1
    assert re.search(r"task failed \(exit code 4\)", result.stderr), result.stderr


@pytest.mark.integration
def test_respawn_restarts_crashing_node(tmp_path: Path) -> None:
    path = _write_graph(tmp_path, {"nodes": [
        _dummy("crasher", "--exit-code", 1, "--after", 0.05, respawn=True, respawn_delay=0.1, max_respawns=3),
    ]})
    result = _run_cli(str(path), "--domain-id", str(TEST_DOMAIN), "--timeout", "20")
    assert result.returncode == 0, result.stderr  # not required: the graph just ends
    assert result.stdout.count("[crasher] dummy start") == 4  # first start + 3 respawns
    assert len(re.findall(r"crasher exited \(exit code 1\); respawning in 0.1 s", result.stderr)) == 3
    assert "crasher exited (exit code 1) after 3 respawn(s)" in result.stderr
    assert len(set(_pids(result.stdout).values())) <= 4


@pytest.mark.integration
def test_sigint_stops_all_children(tmp_path: Path) -> None:
    path = _write_graph(tmp_path, {"nodes": [_dummy("one"), _dummy("two")]})
    live = _LiveLauncher(str(path), "--domain-id", str(TEST_DOMAIN))
    pids = _pids("\n".join(live.wait_for(rf"\[{name}\] dummy start") for name in ("one", "two")))
    start = time.monotonic()
    live.proc.send_signal(signal.SIGINT)
    assert live.finish() == 0, live.stderr
    assert time.monotonic() - start < 4.0
    assert "[one] got SIGINT" in live.lines and "[two] got SIGINT" in live.lines
    assert "received SIGINT" in live.stderr and "SIGKILL" not in live.stderr
    assert not any(_pid_alive(pid) for pid in pids.values())


@pytest.mark.integration
def test_child_ignoring_sigint_gets_sigterm_then_sigkill(tmp_path: Path) -> None:
    path = _write_graph(tmp_path, {"nodes": [
        _dummy("no_int", "--ignore-sigint"),
        _dummy("no_int_no_term", "--ignore-sigint", "--ignore-sigterm"),
    ]})
    live = _LiveLauncher(
        str(path), "--domain-id", str(TEST_DOMAIN), "--sigint-timeout", "0.5", "--sigterm-timeout", "0.5"
    )
    pids = list(_pids("\n".join(live.wait_for(rf"\[{n}\] dummy start") for n in ("no_int", "no_int_no_term"))).values())
    assert len(pids) == 2
    start = time.monotonic()
    live.proc.send_signal(signal.SIGTERM)  # SIGTERM to the launcher behaves like SIGINT
    assert live.finish() == 0, live.stderr
    elapsed = time.monotonic() - start
    assert 0.9 < elapsed < 4.0
    assert "[no_int] ignoring SIGINT" in live.lines and "[no_int] got SIGTERM" in live.lines
    assert "[no_int_no_term] ignoring SIGTERM" in live.lines
    assert "sending SIGTERM to no_int" in live.stderr
    assert re.search(r"sending SIGKILL to no_int_no_term \(pid \d+\)$", live.stderr, re.M), live.stderr
    assert not any(_pid_alive(pid) for pid in pids)


@pytest.mark.integration
def test_output_lines_are_prefixed_whole_and_logged(tmp_path: Path) -> None:
    path = _write_graph(tmp_path, {"nodes": [
        _dummy("a", "--lines", 200, "--width", 300, "--exit-code", 0),
        _dummy("b", "--lines", 200, "--width", 300, "--exit-code", 0),
    ]})
    logs = tmp_path / "logs"
    result = _run_cli(str(path), "--domain-id", str(TEST_DOMAIN), "--log-dir", str(logs))
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    pattern = re.compile(r"^\[(a|b)\] (line (\d+) x{300}|dummy start pid=\d+ name=\1|dummy exit 0)$")
    assert all(pattern.match(line) for line in lines), [l for l in lines if not pattern.match(l)][:3]
    for name in ("a", "b"):
        numbered = [int(m.group(3)) for m in map(pattern.match, lines) if m and m.group(1) == name and m.group(3)]
        assert numbered == list(range(200))
        log_lines = (logs / f"{name}.log").read_text().splitlines()
        assert len(log_lines) == 202 and log_lines[1] == "line 0 " + "x" * 300


@pytest.mark.integration
def test_timeout_stops_graph_cleanly(tmp_path: Path) -> None:
    path = _write_graph(tmp_path, {"nodes": [_dummy("sleeper")]})
    start = time.monotonic()
    result = _run_cli(str(path), "--domain-id", str(TEST_DOMAIN), "--timeout", "0.5")
    assert result.returncode == 0, result.stderr
    assert time.monotonic() - start < 4.0
    assert "timeout of 0.5 s reached" in result.stderr and "[sleeper] got SIGINT" in result.stdout


# ----------------------------------------------------------------------------- Python API


@pytest.mark.integration
def test_graph_process_api_reaps_every_child(tmp_path: Path) -> None:
    (tmp_path / "cfg").mkdir()
    graph = graph_from_dict({"nodes": [
        _dummy("a", "--print-env", "ROS_DOMAIN_ID"),
        _dummy("b", parameters={"answer": 42}, args=["--print-argv"]),
        _dummy("quick", "--exit-code", 0),
        _dummy("victim"),
    ]})
    runner = GraphProcess(output=None, messages=None)
    with runner.start(graph, domain_id=TEST_DOMAIN, config_dir=tmp_path / "cfg") as graph_proc:
        assert graph_proc.wait_for_output(r"env ROS_DOMAIN_ID=", node="a") == f"env ROS_DOMAIN_ID={TEST_DOMAIN}"
        argv_line = graph_proc.wait_for_output(r"^argv ", node="b")
        params_file = re.search(r'"(/[^"]+b\.params\.yaml)"', argv_line).group(1)
        assert yaml.safe_load(Path(params_file).read_text()) == {"/**": {"ros__parameters": {"answer": 42}}}
        graph_proc.wait_for_output(r"dummy exit 0", node="quick")
        graph_proc.wait_for_output(r"dummy start", node="victim")
        pids = graph_proc.node_pids()
        assert all(os.getpgid(pid) == pid for pid in pids.values())  # each node leads its own group
        os.kill(pids["victim"], signal.SIGKILL)  # a child dying behind the launcher's back
        deadline = time.monotonic() + 5
        while ("quick" in graph_proc.node_pids() or "victim" in graph_proc.node_pids()) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert set(graph_proc.node_pids()) == {"a", "b"}
        assert graph_proc.is_running()
        with pytest.raises(TimeoutError):
            graph_proc.wait(0.1)
    assert not graph_proc.is_running()
    assert graph_proc.stop() == 0 and graph_proc.wait(0) == 0
    assert graph_proc.node_pids() == {}
    assert not any(_pid_alive(pid) for pid in pids.values())
    assert not Path(params_file).exists()  # the temporary inline params file is removed


@pytest.mark.integration
def test_graph_process_reports_required_failure() -> None:
    must = _dummy("must", "--exit-code", 5, "--after", 1.0, required=True)
    graph = graph_from_dict({"nodes": [must, _dummy("other")]})
    graph_proc = GraphProcess(output=None, messages=None).start(graph, domain_id=TEST_DOMAIN)
    assert graph_proc.wait(10) == 1
    assert [(f.name, f.returncode) for f in graph_proc.failures] == [("must", 5)]
    assert graph_proc.output_lines("other")[-1] == "got SIGINT"


@pytest.mark.integration
def test_node_that_cannot_exec_counts_as_failed(tmp_path: Path) -> None:
    broken = tmp_path / "broken"
    broken.write_bytes(b"\x00\x01 not a program")
    broken.chmod(0o755)
    graph = graph_from_dict({"nodes": [{"name": "broken", "executable": str(broken), "required": True}, _dummy("ok")]})
    messages = io.StringIO()
    graph_proc = GraphProcess(output=None, messages=messages).start(graph, domain_id=TEST_DOMAIN)
    assert graph_proc.wait(10) == 1
    assert [(f.name, f.returncode) for f in graph_proc.failures] == [("broken", 127)]
    assert "cannot start broken" in messages.getvalue()


@pytest.mark.integration
def test_leftover_grandchildren_are_killed_when_their_node_exits() -> None:
    parent = _dummy("parent", "--grandchild", "--exit-code", 0, "--after", 0.2)
    graph = graph_from_dict({"nodes": [parent, _dummy("other")]})
    with GraphProcess(output=None, messages=None).start(graph, domain_id=TEST_DOMAIN) as graph_proc:
        grandchild = int(graph_proc.wait_for_output(r"grandchild pid=", node="parent").split("=")[1])
        graph_proc.wait_for_output(r"dummy exit 0", node="parent")
        deadline = time.monotonic() + 5
        while _pid_alive(grandchild) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _pid_alive(grandchild)
        assert "other" in graph_proc.node_pids()


@pytest.mark.integration
def test_prefix_colour_only_when_asked(tmp_path: Path) -> None:
    graph = graph_from_dict({"nodes": [_dummy("painted", "--exit-code", 0)]})
    coloured, plain = io.StringIO(), io.StringIO()
    for stream, colour in ((coloured, True), (plain, None)):
        GraphProcess(output=stream, messages=None, colour=colour).start(graph, domain_id=TEST_DOMAIN).wait(10)
    assert "\x1b[" in coloured.getvalue() and "[painted]" in coloured.getvalue()
    assert plain.getvalue().startswith("[painted] dummy start") and "\x1b[" not in plain.getvalue()


def test_foreign_python_scripts_lose_the_wheel_bootstrap_guard(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    ours, theirs = tmp_path / "ours", tmp_path / "theirs"
    ours.write_text(f"#!{sys.executable}\n")
    theirs.write_text("#!/opt/other-venv/bin/python3\n")
    for script in (ours, theirs):
        script.chmod(0o755)
    monkeypatch.setenv("_ROS_WHEELS_BOOTSTRAP_COMPLETE", "1")
    graph = graph_from_dict({"nodes": [
        {"name": "ours", "executable": str(ours)},
        {"name": "theirs", "executable": str(theirs)},
    ]})
    ours_env, theirs_env = (launch.env for launch in plan_graph(graph, TEST_DOMAIN, tmp_path))
    assert ours_env["_ROS_WHEELS_BOOTSTRAP_COMPLETE"] == "1"
    assert "_ROS_WHEELS_BOOTSTRAP_COMPLETE" not in theirs_env and "LD_LIBRARY_PATH" not in theirs_env


@pytest.mark.integration
def test_dotted_override_reaches_the_node_over_a_nested_parameter(domain_id: int) -> None:
    graph = graph_from_dict({"nodes": [{
        "name": "grasp_detection", "executable": PARAM_PROBE, "ends_graph": True,
        "parameters": {"grasp_detection": {"method": "geometric", "threshold_m": 0.3}, "gui": False},
    }]})
    overrides = ["grasp_detection.grasp_detection.method=net", "grasp_detection.gui=true"]
    graph_proc = GraphProcess(output=None, messages=None).start(graph, domain_id=domain_id, overrides=overrides)
    line = graph_proc.wait_for_output(r"^params ", node="grasp_detection", timeout=30.0)
    assert graph_proc.wait(30) == 0
    values = json.loads(line.removeprefix("params "))
    assert values["grasp_detection.method"] == "net" and values["grasp_detection.threshold_m"] == 0.3
    assert values["gui"] is True


# ----------------------------------------------------------------------------- Fast DDS profile


@pytest.mark.integration
def test_image_crosses_processes_with_shipped_fastdds_profile(tmp_path: Path, domain_id: int) -> None:
    """Two rclpy processes started by the launcher exchange 640x480x3 images over the
    16 MiB shared-memory transport of config/fastdds_shm.xml, without XML errors."""
    domain = domain_id  # conftest's private domain for this test
    topic = "/launcher_test/image"
    path = _write_graph(tmp_path, {"nodes": [
        {"name": "image_pub", "executable": IMAGE_PUB, "args": ["--rate", "30"], "remap": {"image": topic}},
        {"name": "image_sub", "executable": IMAGE_SUB, "args": ["--count", "10"], "remap": {"image": topic}},
    ]})
    live = _LiveLauncher(str(path), "--domain-id", str(domain), "--timeout", "45", "--config-dir", str(REPO / "config"))
    report = live.wait_for(r"^\[image_sub\] (received|bad image)", timeout=40.0)
    live.proc.send_signal(signal.SIGINT)
    assert live.finish() == 0, live.stderr
    match = re.search(
        r"received 10 images 640x480x3 bytes=921600 lost=\d+ mean_latency_ms=[\d.]+ shm_segment_bytes=(\d+)", report
    )
    assert match, report
    assert int(match.group(1)) >= 16 * 2**20  # the profile's SHM segment, not the 512 KB default
    everything = "\n".join(live.lines) + live.stderr
    assert "XMLPARSER" not in everything and "Error" not in everything, everything
    assert f"[image_sub] subscribed to {topic}" in live.lines
