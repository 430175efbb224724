"""Running a graph: `GraphProcess` spawns the nodes in start order, supervises and stops them.

Each node runs in its own process group (stdin /dev/null, stdout+stderr to one pipe read by a
thread into an `OutputSink`). Supervision: exit codes, respawns, required nodes, `ends_graph`,
grandchildren left in a node's group. Stopping sends SIGINT to every group, then SIGTERM after
`sigint_timeout` s, then SIGKILL after `sigterm_timeout` s, and reaps every child.
"""
from __future__ import annotations

import atexit
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, TextIO

from graspseg_ros.launch.commands import (
    FASTDDS_PROFILE_ENV,
    FASTDDS_PROFILE_FILENAME,
    NodeLaunch,
    check_domain_id,
    default_domain_id,
    plan_graph,
)
from graspseg_ros.launch.graph import Graph, OverridesLike, apply_overrides, load_graph, resolve_graph_path
from graspseg_ros.launch.output import OutputSink
from graspseg_ros.paths import config_dir as default_config_dir

DEFAULT_SIGINT_TIMEOUT_S = 5.0
DEFAULT_SIGTERM_TIMEOUT_S = 3.0
SIGKILL_WAIT_S = 5.0
POLL_INTERVAL_S = 0.05
SPAWN_FAILED_CODE = 127
EXIT_OK = 0
EXIT_NODE_FAILED = 1


@dataclass
class NodeFailure:
    """A required node that ended the graph: its name and exit code (negative = signal)."""

    name: str
    returncode: int
    reason: str


@dataclass
class _NodeRun:
    launch: NodeLaunch
    proc: subprocess.Popen[bytes] | None = None
    reader: threading.Thread | None = None
    restarts: int = 0
    next_start: float | None = None  # time.monotonic() at which to respawn
    last_returncode: int | None = None
    finished: bool = False

    @property
    def name(self) -> str:
        return self.launch.spec.name

    def alive(self) -> bool:
        return self.proc is not None and not _reap_if_exited(self.proc)


def describe_returncode(code: int) -> str:
    """'exit code 3' or 'killed by SIGSEGV' for a Popen returncode."""
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def _reap_if_exited(proc: subprocess.Popen[bytes]) -> bool:
    """True once `proc` has exited (and is reaped).

    Before reaping, SIGKILL whatever is left in its process group (grandchildren it left
    behind): the not-yet-reaped leader still pins the group id, so the signal cannot reach
    an unrelated group that reused the number. Use this instead of `proc.poll()`.
    """
    if proc.returncode is not None:
        return True
    try:
        exited = os.waitid(os.P_PID, proc.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None
    except ChildProcessError:  # reaped behind our back: the group id is no longer pinned
        return proc.poll() is not None
    if not exited:
        return False
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    return proc.poll() is not None


def _signal_group(proc: subprocess.Popen[bytes], sig: int) -> None:
    """Send `sig` to the child's process group (it leads its own); ignore vanished groups."""
    if _reap_if_exited(proc):
        return
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


_LIVE_GRAPHS: "weakref.WeakSet[GraphProcess]" = weakref.WeakSet()


@atexit.register
def _stop_live_graphs() -> None:
    """Safety net: stop graphs a program forgot to stop before the interpreter exits."""
    for graph in list(_LIVE_GRAPHS):
        graph.stop()


class GraphProcess:
    """A running graph: spawns the nodes, prints their output, respawns, stops and reaps.

    Options: `output` receives the prefixed node output (default sys.stdout; None = only
    kept in memory for `output_lines`/`wait_for_output`), `messages` the launcher's own
    `[launcher]` lines (default sys.stderr), `colour` forces ANSI colours on/off (default:
    when `output` is a tty), timeouts are seconds of the SIGINT -> SIGTERM -> SIGKILL
    escalation on stop, `history` the number of output lines kept in memory.
    """

    _DEFAULT = object()

    def __init__(
        self,
        *,
        output: TextIO | None | object = _DEFAULT,
        messages: TextIO | None | object = _DEFAULT,
        colour: bool | None = None,
        sigint_timeout: float = DEFAULT_SIGINT_TIMEOUT_S,
        sigterm_timeout: float = DEFAULT_SIGTERM_TIMEOUT_S,
        history: int = 10000,
    ) -> None:
        if sigint_timeout < 0 or sigterm_timeout < 0:
            raise ValueError(f"stop timeouts must be >= 0 s, got {sigint_timeout}, {sigterm_timeout}")
        out = sys.stdout if output is GraphProcess._DEFAULT else output
        msg = sys.stderr if messages is GraphProcess._DEFAULT else messages
        self._sink = OutputSink(out, msg, colour, history)  # type: ignore[arg-type]
        self.sigint_timeout = float(sigint_timeout)
        self.sigterm_timeout = float(sigterm_timeout)
        self.graph: Graph | None = None
        self.domain_id: int | None = None
        self.launches: list[NodeLaunch] = []
        self.failures: list[NodeFailure] = []
        self._ended_by = ""  # name of the ends_graph node whose exit (code 0) ended the graph
        self.returncode: int | None = None
        self._runs: list[_NodeRun] = []
        self._all_procs: list[subprocess.Popen[bytes]] = []
        self._readers: list[threading.Thread] = []
        self._lock = threading.RLock()
        self._stop_requested = threading.Event()
        self._hurry = threading.Event()
        self._done = threading.Event()
        self._monitor: threading.Thread | None = None
        self._params_dir: Path | None = None
        self._stop_reason = ""
        self._spawn_failed: list[_NodeRun] = []

    # ----------------------------------------------------------------- public API

    def start(
        self,
        graph_or_path: Graph | str | os.PathLike[str],
        *,
        domain_id: int | None = None,
        overrides: OverridesLike = None,
        log_dir: str | os.PathLike[str] | None = None,
        config_dir: str | os.PathLike[str] | None = None,
        env: Mapping[str, str] | None = None,
    ) -> "GraphProcess":
        """Resolve and start every node; returns self (for `with GraphProcess().start(...)`).

        `graph_or_path`: a Graph, a graph file path or a bare name (see resolve_graph_path).
        `domain_id`: 1..232, default env ROS_DOMAIN_ID or 42. `overrides`: see
        apply_overrides. `log_dir`: also write `<log_dir>/<node>.log`. `config_dir`: where
        params files and the Fast DDS profile are looked up (default paths.config_dir()).
        `env`: base environment instead of os.environ. All validation happens before any
        process starts (GraphError/ValueError).
        """
        if self._monitor is not None:
            raise RuntimeError("GraphProcess.start() called twice; create a new GraphProcess")
        cfg = Path(config_dir) if config_dir is not None else default_config_dir()
        if isinstance(graph_or_path, Graph):
            graph = graph_or_path
        else:
            graph = load_graph(resolve_graph_path(graph_or_path, cfg))
        graph = apply_overrides(graph, overrides)
        domain = check_domain_id(domain_id) if domain_id is not None else default_domain_id(env)
        params_dir = Path(tempfile.mkdtemp(prefix="graspseg-launch-"))
        try:
            launches = plan_graph(graph, domain, cfg, params_dir, env)
            for launch in launches:
                if launch.inline_params_path is not None and launch.inline_params_text is not None:
                    launch.inline_params_path.write_text(launch.inline_params_text, encoding="utf-8")
            names = [launch.spec.name for launch in launches]
            self._sink.set_names(names)
            if log_dir is not None:
                self._sink.open_logs(Path(log_dir), names)
        except BaseException:
            shutil.rmtree(params_dir, ignore_errors=True)
            raise
        self.graph, self.domain_id, self.launches, self._params_dir = graph, domain, launches, params_dir
        self._runs = [_NodeRun(launch) for launch in launches]
        try:
            with self._lock:
                for run in self._runs:
                    self._spawn(run)
        except BaseException:  # e.g. KeyboardInterrupt half-way: leave no child behind
            self._shutdown_children()
            self._finish()
            raise
        unprofiled = [launch.spec.name for launch in launches if FASTDDS_PROFILE_ENV not in launch.env]
        if unprofiled:
            self._sink.message(
                f"warning: {FASTDDS_PROFILE_FILENAME} not found (config dir {cfg}); {', '.join(unprofiled)} "
                "run with Fast DDS defaults (512 KB shared-memory segments, too small for images)"
            )
        started = ", ".join(f"{r.name} (pid {r.proc.pid})" for r in self._runs if r.proc is not None)
        self._sink.message(f"ROS_DOMAIN_ID={domain}: started {started}")
        self._monitor = threading.Thread(target=self._supervise, name="graspseg-launch-monitor", daemon=True)
        self._monitor.start()
        _LIVE_GRAPHS.add(self)
        return self

    def is_running(self) -> bool:
        """True between start() and the moment every child has been reaped."""
        return self._monitor is not None and not self._done.is_set()

    def node_pids(self) -> dict[str, int]:
        """{node name: pid} of the node processes alive right now."""
        with self._lock:
            return {run.name: run.proc.pid for run in self._runs if run.alive() and run.proc is not None}

    def restart_counts(self) -> dict[str, int]:
        """{node name: number of respawns so far}."""
        with self._lock:
            return {run.name: run.restarts for run in self._runs}

    def wait(self, timeout: float | None = None) -> int:
        """Wait until the graph has ended (all children reaped); returns the exit code
        (0 = ok, 1 = a required node failed). TimeoutError if still running after `timeout` s."""
        if self._monitor is None:
            raise RuntimeError("GraphProcess.wait() before start()")
        if not self._done.wait(timeout):
            raise TimeoutError(f"graph still running after {timeout} s")
        assert self.returncode is not None
        return self.returncode

    def stop_requested(self) -> bool:
        """True once a stop was asked for (request_stop, stop) or the graph ended on its own."""
        return self._stop_requested.is_set()

    def request_stop(self, reason: str = "stop requested") -> None:
        """Ask the graph to stop (returns at once; safe in a signal handler)."""
        if not self._stop_requested.is_set():
            self._stop_reason = reason
            self._stop_requested.set()

    def hurry_stop(self) -> None:
        """Cut the current grace period of a stop short (go to the next signal now)."""
        self._hurry.set()

    def stop(self) -> int:
        """Stop the graph (SIGINT, then SIGTERM, then SIGKILL), reap every child, return the
        exit code. Safe to call repeatedly, after the graph ended, or when nodes already died."""
        if self._monitor is None:
            return EXIT_OK
        self.request_stop()
        self._monitor.join()
        if not self._done.is_set():  # the monitor thread died abnormally: clean up here
            self._shutdown_children()
            self._finish()
        assert self.returncode is not None
        return self.returncode

    def output_lines(self, node: str | None = None) -> list[str]:
        """Recent output lines (without prefix), of one node or of all nodes."""
        return self._sink.lines(node)

    def wait_for_output(self, pattern: str | re.Pattern[str], node: str | None = None, timeout: float = 10.0) -> str:
        """First kept output line (of `node`, or any) matching regex `pattern`; waits up to
        `timeout` s for it (TimeoutError, raised at once if the graph has ended). Lines
        printed before the call count too."""
        regex = re.compile(pattern) if isinstance(pattern, str) else pattern
        return self._sink.wait_for(regex, node, timeout, self._done)

    def __enter__(self) -> "GraphProcess":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    # ----------------------------------------------------------------- internals

    def _spawn(self, run: _NodeRun) -> None:
        launch = run.launch
        run.next_start = None
        try:
            proc = subprocess.Popen(
                launch.argv,
                env=launch.env,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                process_group=0,
                close_fds=True,
            )
        except (OSError, ValueError, subprocess.SubprocessError) as exc:
            self._sink.message(f"cannot start {run.name}: {exc}")
            run.proc = None
            run.last_returncode = SPAWN_FAILED_CODE
            self._spawn_failed.append(run)
            return
        run.proc = proc
        self._all_procs.append(proc)
        reader = threading.Thread(
            target=self._pump, args=(run.name, proc), name=f"graspseg-launch-{run.name}", daemon=True
        )
        run.reader = reader
        self._readers.append(reader)
        reader.start()

    def _pump(self, name: str, proc: subprocess.Popen[bytes]) -> None:
        assert proc.stdout is not None
        try:
            for raw in iter(proc.stdout.readline, b""):
                self._sink.line(name, raw.decode("utf-8", "replace").rstrip("\r\n"))
        except (OSError, ValueError):
            pass
        finally:
            try:
                proc.stdout.close()
            except OSError:
                pass

    def _supervise(self) -> None:
        try:
            while not self._stop_requested.is_set():
                with self._lock:
                    self._poll_children()
                    if self.failures or self._ended_by or self._graph_finished():
                        break
                self._stop_requested.wait(POLL_INTERVAL_S)
            if self._stop_requested.is_set():
                self._sink.message(f"{self._stop_reason}; stopping the graph")
        except BaseException as exc:  # never leave children behind
            self._sink.message(f"internal error while supervising: {exc!r}; stopping the graph")
            self.failures.append(NodeFailure("launcher", -1, repr(exc)))
        finally:
            self._stop_requested.set()
            self._shutdown_children()
            self._finish()

    def _graph_finished(self) -> bool:
        return all(run.finished for run in self._runs)

    def _poll_children(self) -> None:
        exited: list[_NodeRun] = []
        for run in self._runs:
            if run.proc is not None and _reap_if_exited(run.proc):
                run.last_returncode = run.proc.returncode
                run.proc = None
                exited.append(run)
        exited += self._spawn_failed
        self._spawn_failed = []
        for run in exited:
            self._handle_exit(run)
        now = time.monotonic()
        for run in self._runs:
            if run.proc is None and run.next_start is not None and now >= run.next_start:
                run.restarts += 1
                self._spawn(run)
                if run.proc is not None:
                    count = f"{run.restarts}/{run.launch.spec.max_respawns}"
                    self._sink.message(f"respawned {run.name} (pid {run.proc.pid}, respawn {count})")

    def _handle_exit(self, run: _NodeRun) -> None:
        spec = run.launch.spec
        code = run.last_returncode if run.last_returncode is not None else SPAWN_FAILED_CODE
        what = describe_returncode(code)
        if spec.respawn and run.restarts < spec.max_respawns:
            run.next_start = time.monotonic() + spec.respawn_delay
            self._sink.message(
                f"{run.name} exited ({what}); respawning in {spec.respawn_delay:g} s "
                f"({run.restarts + 1}/{spec.max_respawns})"
            )
            return
        run.finished = True
        suffix = f" after {run.restarts} respawn(s)" if run.restarts else ""
        if spec.ends_graph:
            if code != 0:
                self._fail(run.name, code, f"{run.name} failed ({what}){suffix}")
            else:
                self._ended_by = run.name
                self._sink.message(f"{run.name} finished ({what}); ending the graph")
            return
        if spec.required:
            others = [r.name for r in self._runs if r is not run and (r.alive() or r.next_start is not None)]
            if code != 0:
                self._fail(run.name, code, f"required node {run.name} failed ({what}){suffix}")
            elif others:
                still = ", ".join(others)
                self._fail(run.name, code, f"required node {run.name} exited ({what}){suffix} while {still} still ran")
            else:
                self._sink.message(f"required node {run.name} finished ({what})")
            return
        self._sink.message(f"{run.name} exited ({what}){suffix}")

    def _fail(self, name: str, code: int, reason: str) -> None:
        self.failures.append(NodeFailure(name, code, reason))
        self._sink.message(f"{reason}; stopping the graph")

    def _wait_until_dead(self, procs: list[subprocess.Popen[bytes]], timeout: float) -> list[subprocess.Popen[bytes]]:
        deadline = time.monotonic() + timeout
        while True:
            alive = [p for p in procs if not _reap_if_exited(p)]
            if not alive or time.monotonic() >= deadline or self._hurry.is_set():
                self._hurry.clear()
                return alive
            time.sleep(0.02)

    def _shutdown_children(self) -> None:
        """SIGINT -> SIGTERM -> SIGKILL every live child's group, then reap all of them."""
        with self._lock:
            for run in self._runs:
                run.next_start = None
            alive = [p for p in self._all_procs if not _reap_if_exited(p)]
        stages = (
            (signal.SIGINT, self.sigint_timeout),
            (signal.SIGTERM, self.sigterm_timeout),
            (signal.SIGKILL, SIGKILL_WAIT_S),
        )
        for sig, timeout in stages:
            if not alive:
                break
            if sig != signal.SIGINT:
                names = ", ".join(self._name_of(p) for p in alive)
                self._sink.message(f"sending {sig.name} to {names}")
            for proc in alive:
                _signal_group(proc, sig)
            alive = self._wait_until_dead(alive, timeout)
        for proc in alive:
            self._sink.message(f"pid {proc.pid} did not die {SIGKILL_WAIT_S:g} s after SIGKILL; leaving it")
        for reader in self._readers:
            reader.join(timeout=2.0)

    def _name_of(self, proc: subprocess.Popen[bytes]) -> str:
        for run in self._runs:
            if run.proc is proc:
                return f"{run.name} (pid {proc.pid})"
        return f"pid {proc.pid}"

    def _finish(self) -> None:
        self._sink.close_logs()
        if self._params_dir is not None:
            shutil.rmtree(self._params_dir, ignore_errors=True)
        self.returncode = EXIT_NODE_FAILED if self.failures else EXIT_OK
        with self._lock:
            for run in self._runs:
                run.proc = None
        if self.failures:
            for failure in self.failures:
                self._sink.message(f"FAILED: {failure.reason}")
        _LIVE_GRAPHS.discard(self)
        self._done.set()
