"""The layers hold: the import-linter contract, no import of the package ``__init__``, and
commands that need no training machinery do not load torch."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "robustrl"


def test_the_layers_contract_holds(repo: Path):
    from importlinter.cli import lint_imports

    assert lint_imports(config_filename=str(repo / "pyproject.toml")) == 0


def _imports_of_the_package(path: Path) -> list[str]:
    """``import robustrl`` and ``from robustrl import NAME`` where NAME is no submodule."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [f"import {a.name}" for a in node.names if a.name == "robustrl"]
        elif isinstance(node, ast.ImportFrom) and node.module == "robustrl" and node.level == 0:
            for alias in node.names:
                submodule = PACKAGE / alias.name
                if not (submodule.with_suffix(".py").is_file() or submodule.is_dir()):
                    found.append(f"from robustrl import {alias.name}")
    return found


def test_no_module_imports_the_package_init():
    offenders = {
        str(path.relative_to(PACKAGE)): found
        for path in sorted(PACKAGE.rglob("*.py"))
        if path.name != "__init__.py" or path.parent != PACKAGE
        if (found := _imports_of_the_package(path))
    }
    assert offenders == {}


@pytest.mark.parametrize("args", [["--help"], ["schema", "--check"], ["--version"]])
def test_commands_without_training_do_not_load_torch(repo: Path, args: list[str]):
    code = (
        "import json, sys\n"
        "from robustrl.cli import main\n"
        f"code = main({args!r})\n"
        "print(json.dumps({'code': code, 'torch': 'torch' in sys.modules}))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=repo, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    outcome = json.loads(done.stdout.strip().splitlines()[-1])
    assert outcome == {"code": 0, "torch": False}
