"""What the measurement apps share: the command line that made a report, and writing it."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def command_line(module: str, argv: list[str] | None) -> str:
    """``python -m MODULE ARGS`` as the user typed it (``argv`` None: ``sys.argv``)."""
    return " ".join([f"python -m {module}", *(sys.argv[1:] if argv is None else argv)])


def under_command(command: str, table: str) -> str:
    """Markdown: ``table`` under the command line that made it (the docs include such files)."""
    return f"```text\n{command}\n```\n\n{table}"


def write_doc(doc: str, command: str, table: str) -> None:
    """Write :func:`under_command` to the file ``doc`` (folders made); nothing for ``""``."""
    if doc:
        Path(doc).parent.mkdir(parents=True, exist_ok=True)
        Path(doc).write_text(under_command(command, table))


def write_report(text: str, out_dir: str | Path, name: str, doc: str = "") -> None:
    """Write a markdown report to ``OUT_DIR/NAME`` and, when given, to ``doc`` too; print it."""
    for path in [Path(out_dir) / name] + ([Path(doc)] if doc else []):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    print(text)


def write_results(results: dict, text: str, out_dir: str | Path) -> None:
    """``OUT_DIR/results.json`` (the measurements) and ``OUT_DIR/table.md`` (``text``, printed)."""
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    (Path(out_dir) / "results.json").write_text(json.dumps(results, indent=2))
    write_report(text, out_dir, "table.md")
