"""The documentation site builds without warnings, and its API reference shows every public
class and function of the modules it documents, each under its own anchor."""

import importlib
import inspect
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def documented_modules() -> dict[str, str]:
    """Module -> API page (``docs/api/NAME.md`` -> ``api/NAME``) of every ``::: module``."""
    found = {}
    for page in sorted((ROOT / "docs" / "api").glob("*.md")):
        for module in re.findall(r"^::: ([\w.]+)$", page.read_text(), flags=re.M):
            found[module] = f"api/{page.stem}"
    return found


def public_names(module_name: str) -> set[str]:
    """Classes and functions a module defines (not imports) whose names do not start with _."""
    module = importlib.import_module(module_name)
    return {name for name, value in vars(module).items()
            if not name.startswith("_") and (inspect.isclass(value) or inspect.isfunction(value))
            and getattr(value, "__module__", None) == module_name}


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site")
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                           str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert done.returncode == 0, done.stderr[-3000:]
    return out


def test_the_api_reference_covers_the_public_library():
    modules = documented_modules()
    for name in ("ove6d.estimator", "ove6d.codebook_db", "ove6d.pretrained", "ove6d.metrics",
                 "ove6d.identification", "ove6d.segmentation.segmenter", "envs.wrappers"):
        assert name in modules, name


@pytest.mark.parametrize("module_name", sorted(documented_modules()))
def test_every_public_name_has_its_entry(site, module_name):
    html = (site / documented_modules()[module_name] / "index.html").read_text()
    missing = [name for name in sorted(public_names(module_name))
               if f'id="{module_name}.{name}"' not in html]
    assert not missing, f"{module_name}: {missing}"
