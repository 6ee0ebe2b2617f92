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


DEFAULT_VIEWS = 4000
"""The codebook size N of every command's default (the paper's)."""


def default_codebook_dir(views: int = DEFAULT_VIEWS) -> str:
    """Where the procedural pools' codebooks of N = ``views`` are shared:
    ``cache_dir("codebooks")`` for the default N, ``codebooks-nN`` beside it for any other, so
    that a short run with few views (a test, an example) does not replace the default
    codebooks (a database keeps one codebook per object id)."""
    if views == DEFAULT_VIEWS:
        return str(cache_dir("codebooks"))
    return str(cache_dir(f"codebooks-n{views}"))


def resolve_codebook_dir(db_dir: str, views: int) -> str:
    """``db_dir``, or for ``""`` (the configs' default) the user cache's folder for ``views``
    (:func:`default_codebook_dir`)."""
    return db_dir or default_codebook_dir(views)
