"""A plain ``pip install .`` (no extras) has every package a command imports: each third-party
module imported anywhere in the shipped packages is a runtime dependency of the distribution."""

from __future__ import annotations

import ast
import re
import sys
from importlib.metadata import packages_distributions, requires
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ("busr", "bus", "codegen", "sil", "pil")


def _imported_top_level() -> dict[str, str]:
    """top-level module -> a file importing it, over every shipped module."""
    found: dict[str, str] = {}
    for pkg in SHIPPED:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                for name in names:
                    top = name.split(".")[0]
                    if (path.parent / f"{top}.py").is_file():  # a sibling module (an export's tools/)
                        continue
                    found.setdefault(top, str(path.relative_to(ROOT)))
    return found


def _runtime_requirements() -> set[str]:
    out = set()
    for req in requires("busr") or []:
        if "extra ==" in req:
            continue
        out.add(re.split(r"[<>=!~; \[]", req, maxsplit=1)[0].lower().replace("_", "-"))
    return out


def test_every_third_party_import_is_a_runtime_dependency() -> None:
    dists = packages_distributions()
    runtime = _runtime_requirements()
    missing = []
    for module, where in sorted(_imported_top_level().items()):
        if module in sys.stdlib_module_names or module in SHIPPED or module == "__future__":
            continue
        names = {d.lower().replace("_", "-") for d in dists.get(module, [module])}
        if not names & runtime:
            missing.append(f"{module} ({where}; distribution {', '.join(sorted(names))})")
    assert not missing, "imported but not a runtime dependency: " + "; ".join(missing)


def test_the_cli_tools_are_runtime_dependencies() -> None:
    assert {
        "cantools",
        "pyserial",
        "python-can",
        "argcomplete",
        "tqdm",
        "matplotlib",
    } <= _runtime_requirements()
