"""Keep numpy's BLAS off the cores torch is using (a process-wide setting, applied by the nodes and benchmarks).

numpy's bundled OpenBLAS starts one worker thread per core; after a BLAS call those workers keep spinning for a
while and, on a 2-core machine, take a core away from the next torch convolution (docs/segmentation.md).
``OPENBLAS_NUM_THREADS=1`` only works if set before numpy is imported, which an entry point cannot promise, so
`limit_blas_threads` changes the thread count of the already loaded OpenBLAS through its C API instead.
"""
from __future__ import annotations

import ctypes
import importlib
import os
from pathlib import Path

# symbol names of the setter / getter: numpy 2 wheels (scipy-openblas, 64-bit ints), then a plain OpenBLAS
_SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads", "openblas_set_num_threads64_",
            "openblas_set_num_threads")
_GETTERS = tuple(name.replace("_set_", "_get_") for name in _SETTERS)


def _openblas_libraries(maps: str | os.PathLike[str] = "/proc/self/maps") -> list[str]:
    """Paths of the loaded shared libraries whose file name mentions openblas (empty where maps cannot be read)."""
    try:
        text = Path(maps).read_text()
    except OSError:
        return []
    found: list[str] = []
    for line in text.splitlines():
        fields = line.split(maxsplit=5)  # address perms offset device inode [path]
        name = Path(fields[5]).name.lower() if len(fields) == 6 else ""
        if "openblas" in name and ".so" in name and fields[5] not in found:
            found.append(fields[5])
    return found


def _openblas_functions(names: tuple[str, ...]) -> list:
    """For every loaded OpenBLAS, the first of ``names`` it exports (libraries exporting none are skipped)."""
    importlib.import_module("numpy")  # loads numpy's copy
    found = []
    for path in _openblas_libraries():
        library = ctypes.CDLL(path)
        function = next((getattr(library, name) for name in names if hasattr(library, name)), None)
        if function is not None:
            found.append(function)
    return found


def blas_threads() -> int | None:
    """Thread count of the first loaded OpenBLAS (numpy's, or one bundled by scipy / OpenCV), or None where it cannot
    be read."""
    getters = _openblas_functions(_GETTERS)
    return int(getters[0]()) if getters else None


def limit_blas_threads(threads: int = 1) -> bool:
    """Set every loaded OpenBLAS (numpy's, and the copies scipy and OpenCV bundle) to ``threads`` worker threads;
    True if at least one was set, False if none was found (then nothing changes). ``OPENBLAS_NUM_THREADS`` in the
    environment wins: if it is set, nothing is changed either. The libraries are found among the process's mapped
    files (``/proc/self/maps``, Linux) and their ``*openblas_set_num_threads*`` symbol is called, the way
    threadpoolctl does; where that is not possible (another BLAS, another OS) nothing changes."""
    if int(threads) != threads or threads < 1:
        raise ValueError(f"threads must be an int >= 1, got {threads}")
    if os.environ.get("OPENBLAS_NUM_THREADS"):
        return False
    setters = _openblas_functions(_SETTERS)
    for setter in setters:
        setter(int(threads))
    return bool(setters)
