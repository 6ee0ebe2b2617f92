"""The user cache shared by every command: codebooks of the procedural pools, collision pieces.

Convention: ``$OVE6D_CACHE`` when set, else ``$XDG_CACHE_HOME/ove6d``, else ``~/.cache/ove6d``;
one subfolder per kind of store. Nothing here depends on the folder a command runs from.
"""

from __future__ import annotations

import os
from pathlib import Path


def cache_root() -> Path:
    """The cache root (not created)."""
    if os.environ.get("OVE6D_CACHE"):
        return Path(os.environ["OVE6D_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "ove6d"


def cache_dir(kind: str) -> Path:
    """The cache folder of one kind of store (``codebooks``, ``collision``); not created."""
    if not kind or "/" in kind or kind.startswith("."):
        raise ValueError(f"cache kind must be a plain folder name, got {kind!r}")
    return cache_root() / kind


def default_codebook_dir() -> str:
    """Where the procedural pools' codebooks are shared: ``cache_dir("codebooks")``."""
    return str(cache_dir("codebooks"))
