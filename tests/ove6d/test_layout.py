"""The library imports no application: no ``envs``, ``agents``, ``ove6d.apps``, Gymnasium or
stable-baselines3, whichever of its modules a user imports."""

import pkgutil
import subprocess
import sys

import ove6d

FORBIDDEN = ("envs", "agents", "ove6d.apps", "gymnasium", "stable_baselines3")


def _library_modules() -> list[str]:
    return sorted(m.name for m in pkgutil.walk_packages(ove6d.__path__, "ove6d.")
                  if not m.name.startswith("ove6d.apps"))


def _imported_after(modules: list[str]) -> set[str]:
    code = ("import importlib, sys\n"
            f"for name in {modules!r}:\n    importlib.import_module(name)\n"
            "print('\\n'.join(sys.modules))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True)
    return set(result.stdout.split())


def _forbidden(loaded: set[str]) -> list[str]:
    return sorted(m for m in loaded if any(m == f or m.startswith(f + ".") for f in FORBIDDEN))


def test_the_estimator_imports_no_application():
    assert _forbidden(_imported_after(["ove6d.estimator"])) == []


def test_no_library_module_imports_an_application():
    modules = _library_modules()
    assert {"ove6d.estimator", "ove6d.objects.library", "ove6d.training.trainer"} <= set(modules)
    assert _forbidden(_imported_after(modules)) == []


def test_load_pretrained_is_a_package_attribute():
    assert callable(ove6d.load_pretrained)
