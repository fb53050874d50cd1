"""The package's import graph keeps its boundaries (see docs/conventions.md, Boundaries).

The rule, checked over every ``import`` in ``grasp_studio/**/*.py`` (lazy and ``TYPE_CHECKING``
imports included):

* A subpackage (``grasp_studio/<package>/``) is used through its ``__init__``: a module outside
  it imports ``grasp_studio.<package>`` (or names from it), never ``grasp_studio.<package>.<m>``.
  Inside the package its modules import each other freely.
* A top-level module (``grasp_studio/<m>.py``) is a stage of its own and public, unless its name
  starts with ``_``: a ``_private`` module is only for its own package.
* The one entry point, ``grasp_studio.cli``, builds its table from the command modules.
* ``grasp_studio.commands`` (the command line) is imported by nothing but itself and the cli.
* PyBullet is imported only under ``simulation/``; viser only under ``studio/``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "grasp_studio"
# Entry point → the package whose modules it may import directly.
ENTRY_POINTS = {"grasp_studio.cli": "grasp_studio.commands"}
# Third-party packages → the only subpackage that may import them.
CONFINED = {
    "pybullet": "grasp_studio.simulation",
    "pybullet_utils": "grasp_studio.simulation",
    "pybullet_data": "grasp_studio.simulation",
    "viser": "grasp_studio.studio",
}


def _modules() -> dict[str, Path]:
    modules = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    return modules


MODULES = _modules()
PACKAGES = {name for name, path in MODULES.items() if path.name == "__init__.py"}


def _home(module: str) -> str:
    """The package a module belongs to (a package's ``__init__`` belongs to the package)."""
    return module if module in PACKAGES else module.rpartition(".")[0]


def _imports(module: str) -> list[tuple[int, str]]:
    """``(line, imported module)`` of every import in ``module``; ``from p import m`` counts as
    an import of ``p.m`` when ``p.m`` is a module."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = _home(module).split(".")[: len(_home(module).split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            found.append((node.lineno, base))
            found += [
                (node.lineno, f"{base}.{alias.name}")
                for alias in node.names
                if f"{base}.{alias.name}" in MODULES
            ]
    return found


def _violation(module: str, target: str) -> str | None:
    """Why ``module`` may not import ``target`` (None: it may)."""
    top = target.split(".")[0]
    if top in CONFINED:
        allowed = CONFINED[top]
        inside = module == allowed or module.startswith(f"{allowed}.")
        return None if inside else f"{top} is imported only under {allowed}"
    if target not in MODULES:
        return None  # another third-party or standard-library module
    home = _home(module)
    into_commands = target == "grasp_studio.commands" or target.startswith("grasp_studio.commands.")
    if into_commands and not (home == "grasp_studio.commands" or module in ENTRY_POINTS):
        return "the command line (grasp_studio.commands) is imported only by itself and cli"
    if target in PACKAGES:
        return None
    target_home = _home(target)
    if target_home == home or ENTRY_POINTS.get(module) == target_home:
        return None
    if target.rpartition(".")[2].startswith("_"):
        return f"{target} is private to {target_home}"
    if target_home == "grasp_studio":
        return None  # a top-level stage module: public
    return f"{target} is inside {target_home}: import it from {target_home}"


def violations() -> list[str]:
    found = []
    for module in MODULES:
        for line, target in _imports(module):
            why = _violation(module, target)
            if why is not None:
                found.append(f"{MODULES[module].relative_to(PACKAGE.parent)}:{line}: {why}")
    return found


def test_no_module_reaches_past_another_package_s_init() -> None:
    assert violations() == []


@pytest.mark.parametrize(
    ("module", "target", "allowed"),
    [
        ("grasp_studio.studio.session", "grasp_studio.simulation", True),
        ("grasp_studio.studio.session", "grasp_studio.simulation.perception", False),
        ("grasp_studio.studio.session", "grasp_studio.studio.label_state", True),
        ("grasp_studio.studio.teach", "grasp_studio.commands", False),
        ("grasp_studio.studio.teach", "grasp_studio.resources", True),
        ("grasp_studio.commands.sweep", "grasp_studio.commands.batch", True),
        ("grasp_studio.commands.studio", "grasp_studio.studio.server", False),
        ("grasp_studio.cli", "grasp_studio.commands.sweep", True),
        ("grasp_studio.pipeline", "grasp_studio.planner.plan", False),
        ("grasp_studio.planner.plan", "grasp_studio.voxelize", True),
        ("grasp_studio.planner.plan", "pybullet", False),
        ("grasp_studio.simulation.scene", "pybullet_utils.bullet_client", True),
        ("grasp_studio.studio.view", "viser", True),
        ("grasp_studio.commands.planning", "viser", False),
    ],
)
def test_the_rule_itself(module: str, target: str, allowed: bool) -> None:
    """The checker can fail: each kind of edge is judged as the module docstring says."""
    assert (_violation(module, target) is None) is allowed


def test_a_private_module_of_another_package_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(MODULES, "grasp_studio._hidden", PACKAGE / "_hidden.py")
    monkeypatch.setitem(MODULES, "grasp_studio.planner._inner", PACKAGE / "planner/_inner.py")
    assert "private" in (_violation("grasp_studio.studio.view", "grasp_studio._hidden") or "")
    assert _violation("grasp_studio.pipeline", "grasp_studio.planner._inner") is not None
    assert _violation("grasp_studio.planner.plan", "grasp_studio.planner._inner") is None


def test_every_import_of_the_package_names_a_module_that_exists() -> None:
    # mypy's ignore_missing_imports would let a renamed module's old name through, and an
    # editable install elsewhere can still answer it: the tree itself must have it.
    missing = [
        f"{MODULES[module]}:{line}: {target}"
        for module in MODULES
        for line, target in _imports(module)
        if target.startswith("grasp_studio") and target not in MODULES
    ]
    assert missing == []
