"""Layers point one way: the flock math and the config sections never import the application.

An AST scan of every import (module level, under ``TYPE_CHECKING`` and inside functions)
checks the rules; a fresh interpreter checks that they hold at run time, whichever module
is imported first.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "swarm_bridge"
SECTION_MODULES = ("section.py", "run_params.py", "flock/params.py", "share/params.py",
                   "agent/params.py", "sitl/params.py", "keys/params.py")


def imported(path: Path) -> set[str]:
    """Every swarm_bridge module that ``path`` imports, relative imports resolved."""
    package = path.relative_to(PACKAGE.parent).with_suffix("").parts[:-1]
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join([*package[:len(package) - node.level + 1], base]).rstrip(".")
            names.add(base)
    return {n for n in names if n == "swarm_bridge" or n.startswith("swarm_bridge.")}


def test_flock_imports_only_flock_and_the_section_base() -> None:
    for path in sorted((PACKAGE / "flock").glob("*.py")):
        outside = {n for n in imported(path)
                   if not n.startswith("swarm_bridge.flock") and n != "swarm_bridge.section"}
        assert not outside, f"{path.name} imports {sorted(outside)}"


def test_sections_import_only_the_section_base() -> None:
    for name in SECTION_MODULES:
        own = "swarm_bridge.flock" if name.startswith("flock/") else "swarm_bridge.section"
        outside = {n for n in imported(PACKAGE / name)
                   if n != "swarm_bridge.section" and not n.startswith(own)}
        assert not outside, f"{name} imports {sorted(outside)}"


def test_packages_holding_a_section_import_nothing_on_their_own() -> None:
    # importing a section runs its package's __init__: it must not load the package's
    # code (python-control, the agent, which reads the assembled config) or a cycle
    for name in ("flock", "share", "agent", "sitl", "keys"):
        assert not imported(PACKAGE / name / "__init__.py"), name


def test_only_the_application_imports_the_loader() -> None:
    lower = [*(PACKAGE / "flock").glob("*.py"), *(PACKAGE / "share").glob("*.py"),
             *(PACKAGE / "link").glob("*.py"), PACKAGE / "metrics.py", PACKAGE / "frames.py",
             PACKAGE / "errors.py", *(PACKAGE / name for name in SECTION_MODULES)]
    for path in lower:
        assert "swarm_bridge.config" not in imported(path), path


FLOCK_ALONE = """
import sys
import swarm_bridge.flock.law, swarm_bridge.metrics
app = ("swarm_bridge.config", "swarm_bridge.share", "swarm_bridge.agent", "swarm_bridge.sitl",
       "swarm_bridge.commands", "swarm_bridge.numsim")
loaded = sorted(m for m in sys.modules if m.startswith(app))
assert not loaded, loaded
"""


@pytest.mark.protocol
@pytest.mark.parametrize("code", [FLOCK_ALONE, "import swarm_bridge.config",
                                  "import swarm_bridge.agent, swarm_bridge.config"])
def test_fresh_interpreter_imports(code: str) -> None:
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, check=False)
    assert done.returncode == 0, done.stderr
