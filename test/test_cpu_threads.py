"""graspseg_ros.runtime.cpu_threads: numpy's OpenBLAS is found in the process maps and its thread count changed at
run time."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from graspseg_ros.runtime.cpu_threads import _openblas_libraries, limit_blas_threads

PROBE = """
import json, sys
from graspseg_ros.runtime.cpu_threads import blas_threads, limit_blas_threads
before = blas_threads()
changed = limit_blas_threads(int(sys.argv[1]))
print(json.dumps({"before": before, "changed": changed, "after": blas_threads()}))
"""


def probe(threads: int, env_threads: str | None) -> dict:
    """Run the probe in a fresh interpreter (the thread count is process-wide) with OPENBLAS_NUM_THREADS as given."""
    env = {k: v for k, v in os.environ.items()  # OpenBLAS also reads the other two
           if k not in ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")}
    if env_threads is not None:
        env["OPENBLAS_NUM_THREADS"] = env_threads
    out = subprocess.run([sys.executable, "-c", PROBE, str(threads)], env=env, capture_output=True, text=True,
                         timeout=60, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_maps_parsing_finds_each_openblas_library_once(tmp_path):
    maps = tmp_path / "maps"
    maps.write_text(
        "7f00-7f01 r--p 00000000 08:01 123 /venv/numpy.libs/libscipy_openblas64_-32a4b2a6.so\n"
        "7f01-7f02 r-xp 00001000 08:01 123 /venv/numpy.libs/libscipy_openblas64_-32a4b2a6.so\n"
        "7f02-7f03 rw-p 00000000 00:00 0 \n"
        "7f03-7f04 r--p 00000000 08:01 124 /usr/lib/libopenblas_notes.txt\n"
        "7f04-7f05 r--p 00000000 08:01 125 /usr/lib/x86_64-linux-gnu/libm.so.6\n")
    assert _openblas_libraries(maps) == ["/venv/numpy.libs/libscipy_openblas64_-32a4b2a6.so"]
    assert _openblas_libraries(tmp_path / "missing") == []


def test_the_loaded_openblas_is_set_to_one_thread():
    result = probe(1, None)
    if result["before"] is None:
        pytest.skip("numpy here is not linked to an OpenBLAS that exposes its thread count")
    assert result["changed"] is True and result["after"] == 1
    if (os.cpu_count() or 1) > 1:
        assert result["before"] > 1  # the default it replaces: one worker per core


def test_an_explicit_environment_setting_wins():
    result = probe(1, "2")
    if result["before"] is None:
        pytest.skip("numpy here is not linked to an OpenBLAS that exposes its thread count")
    expected = min(2, os.cpu_count() or 1)  # OpenBLAS caps the variable at the core count
    assert result == {"before": expected, "changed": False, "after": expected}


@pytest.mark.parametrize("threads", [0, -1, 1.5])
def test_bad_thread_counts_are_refused(threads):
    with pytest.raises(ValueError, match="threads"):
        limit_blas_threads(threads)  # type: ignore[arg-type]
