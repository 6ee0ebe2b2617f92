"""Memory of processes: a ceiling on one's address space, resident sizes and high-water marks.

Linux only (``/proc``). Used by the CoACD worker of onboarding, by the benchmarks and fuzz
harness that measure it, and by the environment soak's memory check.
"""

from __future__ import annotations

import resource
from pathlib import Path


def cap_address_space(limit_mb: int) -> None:
    """Lower this process's soft and hard ``RLIMIT_AS`` to ``limit_mb`` MiB (never raise them):
    past it allocations fail (``MemoryError``, ``std::bad_alloc``) instead of the machine
    running out of memory."""
    if limit_mb < 1:
        raise ValueError(f"memory limit must be >= 1 MB, got {limit_mb}")
    limit = limit_mb * 2**20
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def peak_rss_mb(pid: int | str = "self") -> float:
    """Resident high-water mark (``VmHWM``) of process ``pid``, MiB; 0 when it is gone or
    unreadable (an exited process, another user's). The kernel keeps it apart from ``VmRSS``:
    an earlier ``resident_mb`` reading may exceed it by a few pages."""
    return _status_mb(pid, "VmHWM")


def resident_mb(pid: int | str = "self") -> float:
    """Resident size now (``VmRSS``) of process ``pid``, MiB; 0 when it is gone or
    unreadable."""
    return _status_mb(pid, "VmRSS")


def private_mb(pid: int | str = "self") -> float:
    """Resident memory of process ``pid`` that only it holds (``RssAnon + RssShmem``: heap,
    stacks, anonymous maps), MiB; 0 when unreadable. What ``resident_mb`` adds to it are pages
    of mapped files (``RssFile``: shared libraries, memory-mapped codebooks), which the kernel
    can drop and read again, and which a process cannot hold more of than the files' sizes."""
    status = _status(pid)
    return (status.get("RssAnon", 0) + status.get("RssShmem", 0)) / 1024


def _status_mb(pid: int | str, key: str) -> float:
    """Field ``key`` (kB) of ``/proc/<pid>/status`` in MiB; 0 when unreadable."""
    return _status(pid).get(key, 0) / 1024


def _status(pid: int | str) -> dict[str, int]:
    """The kB fields of ``/proc/<pid>/status`` (``{"VmRSS": 123456, ...}``); empty when
    unreadable."""
    try:
        lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    except OSError:
        return {}
    fields = {}
    for line in lines:
        key, _, value = line.partition(":")
        if value.strip().endswith(" kB"):
            fields[key] = int(value.split()[0])
    return fields


def reset_peak_rss() -> None:
    """Start this process's high-water mark afresh at its current resident size."""
    Path("/proc/self/clear_refs").write_text("5")
