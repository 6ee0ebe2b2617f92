"""Writing files so that a reader never sees half of one: a temporary sibling, then a rename."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path


def write_atomically(path: str | Path, write: Callable[[str], object]) -> Path:
    """Call ``write(tmp)`` on a temporary sibling ``NAME.tmp.SUFFIX`` of ``path`` (the suffix
    kept, so writers that add one, as ``np.savez``, keep the name), then rename it onto
    ``path`` (atomic on one file system). Returns ``path``."""
    path = Path(path)
    tmp = path.with_name(f"{path.stem}.tmp{path.suffix}")
    write(str(tmp))
    os.replace(tmp, path)
    return path
