"""Every declared dependency is used outside the tests."""

from __future__ import annotations

import ast
import inspect
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SOURCES = ("src", "envs", "recipes")
# Distribution name -> top-level module, where they differ.
MODULES = {"dm-control": "dm_control", "dm-env": "dm_env", "hydra-core": "hydra", "pyyaml": "yaml"}
# Used without an import statement of ours, and how.
RUNTIME_ONLY = {"daqp": "the QP backend qpsolvers loads for the RRMC prior's default solver"}


def declared() -> list[str]:
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    return [re.split(r"[<>=!~\[ ;]", spec, maxsplit=1)[0].lower() for spec in project["dependencies"]]


def imported_modules() -> set[str]:
    modules = set()
    for folder in SOURCES:
        for path in (REPO / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Import):
                    modules.update(alias.name.split(".")[0] for alias in node.names)
                elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    modules.add(node.module.split(".")[0])
    return modules


def test_every_declared_dependency_is_imported_outside_the_tests():
    modules = imported_modules()
    unused = [name for name in declared() if name not in RUNTIME_ONLY and MODULES.get(name, name) not in modules]
    assert not unused, f"declared but never imported in {SOURCES}: {unused}"


def test_daqp_is_the_rrmc_priors_default_qp_backend():
    import qpsolvers

    from bcf_trl.priors.manipulation import RRMCController

    assert "daqp" in declared() and "daqp" in qpsolvers.available_solvers
    assert inspect.signature(RRMCController.__init__).parameters["solver"].default == "daqp"


def test_every_package_folder_is_installed():
    """A non-editable ``pip install .`` ships only the packages pyproject lists: a missing one breaks imports."""
    tomllib = pytest.importorskip("tomllib")
    setuptools = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = set()
    for name, folder in setuptools["package-dir"].items():
        root = REPO / folder
        for init in root.rglob("__init__.py"):
            relative = init.parent.relative_to(root).parts
            found.add(".".join([name, *relative]))
    assert found <= set(setuptools["packages"]), f"not in [tool.setuptools] packages: {sorted(found - set(setuptools['packages']))}"
