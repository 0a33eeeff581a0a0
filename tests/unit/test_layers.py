"""Three floors, arrows only downwards: evaluation -> services -> common.

A service package (`services/<name>/`) imports only `common` and itself: what runs on the robot
never depends on another service's modules, on the demo or on the tools that measure it.
`services/warm.py` (set-up: compiles the services' numba functions) may import services.
"""

from __future__ import annotations

import ast
from pathlib import Path

from common.paths import ROOT

PROJECT = ("common", "services", "evaluation")


def imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every absolute import of a project module in the file, lazy ones too."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module))
    return [(line, m) for line, m in out if m.split(".")[0] in PROJECT]


def modules(floor: str) -> list[Path]:
    return sorted(p for p in (ROOT / floor).rglob("*.py") if "__pycache__" not in p.parts)


def where(p: Path, line: int) -> str:
    return f"{p.relative_to(ROOT)}:{line}"


def test_common_imports_only_common():
    bad = [
        f"{where(p, line)} imports {m}"
        for p in modules("common")
        for line, m in imports(p)
        if not m.startswith("common")
    ]
    assert not bad, "\n".join(bad)


def test_a_service_imports_only_common_and_itself():
    bad = []
    for p in modules("services"):
        rel = p.relative_to(ROOT / "services")
        if len(rel.parts) == 1:  # services/warm.py, services/__init__.py: not a service
            bad += [
                f"{where(p, line)} imports {m}"
                for line, m in imports(p)
                if m.startswith("evaluation")
            ]
            continue
        own = f"services.{rel.parts[0]}"
        for line, m in imports(p):
            if (
                m != "common"
                and not m.startswith("common.")
                and m != own
                and not m.startswith(own + ".")
            ):
                bad.append(f"{where(p, line)} imports {m}")
    assert not bad, "\n".join(bad)


def test_relative_imports_stay_inside_their_package():
    # `from ..x import` would hide a cross-package import from the checks above
    bad = []
    for floor in PROJECT:
        for p in modules(floor):
            for node in ast.walk(ast.parse(p.read_text())):
                if isinstance(node, ast.ImportFrom) and node.level > 1:
                    bad.append(where(p, node.lineno))
    assert not bad, "\n".join(bad)


def test_the_checks_see_the_imports_they_police():
    # the rule above must look at lazy imports inside functions too
    found = {m for p in modules("evaluation") for _, m in imports(p)}
    assert any(m.startswith("services.") for m in found)
    assert any(m.startswith("common.") for m in found)
