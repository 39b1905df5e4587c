"""Layering: controller/ never imports sim/ (nor tools/); bridge/ imports nothing of ours."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FORBIDDEN = {
    "controller": {"sim", "tools"},
    "bridge": {"sim", "tools", "controller", "fullcar"},
}


def imported_packages(path: Path) -> set[str]:
    """Top-level package of every import in a module (absolute and ``from`` imports)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr == "import_module" and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            out.add(node.args[0].value.split(".")[0])
    return out


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_imports_only_allowed_layers(package: str) -> None:
    files = sorted((ROOT / package).rglob("*.py"))
    assert files, f"no modules found under {package}/"
    bad = {
        str(f.relative_to(ROOT)): sorted(imported_packages(f) & FORBIDDEN[package]) for f in files
    }
    bad = {k: v for k, v in bad.items() if v}
    assert not bad, f"{package}/ imports forbidden packages: {bad}"


def test_scanner_sees_imports(tmp_path: Path) -> None:
    src = tmp_path / "m.py"
    src.write_text("import sim.plant\nfrom sim import roads\nimport importlib\n"
                   "importlib.import_module('sim.metrics')\nfrom . import x\n")
    assert imported_packages(src) == {"sim", "importlib"}
