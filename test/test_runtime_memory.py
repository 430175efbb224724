"""release_free_memory: glibc gives back the free pages in the middle of its heap, which free() alone keeps."""
from __future__ import annotations

from graspseg_ros.runtime.memory import _libc, release_free_memory


def _rss_kb() -> int:
    with open("/proc/self/status") as status:
        return next(int(line.split()[1]) for line in status if line.startswith("VmRSS"))


def _freed_heap(trim: bool) -> int:
    """RSS (kB) let go after freeing ~100 MB of malloc blocks under a block that pins the heap's top."""
    junk = [bytes(2000) for _ in range(50_000)]  # above pymalloc's 512 B: glibc's heap, below its mmap threshold
    pin = [bytes(2000) for _ in range(10)]
    peak = _rss_kb()
    del junk
    if trim:
        release_free_memory()
    freed = peak - _rss_kb()
    del pin
    release_free_memory()
    return freed


def test_free_pages_under_a_pinned_top_are_given_back_only_when_trimmed():
    if _libc() is None:
        assert release_free_memory() is False
        return
    assert _freed_heap(trim=False) < 20_000
    assert _freed_heap(trim=True) > 60_000
