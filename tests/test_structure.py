"""The code's structure: ``ruff check`` is clean (``[tool.ruff]`` in pyproject.toml), no import
cycle, and stages import only the stages upstream of them (DESIGN.md's flow)."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


def _ruff() -> list[str]:
    exe = Path(sys.executable).with_name("ruff")
    if exe.is_file():
        return [str(exe)]
    found = shutil.which("ruff")
    if found is None:
        pytest.skip("ruff is not installed (pip install -e '.[test]' brings it)")
    return [found]


def test_ruff_check_is_clean():
    proc = subprocess.run([*_ruff(), "check", "--no-cache", "."], cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]


# ------------------------------------------------------------------------------------------
# imports: no cycle (deferred imports inside functions included), stages downstream only

#: rank of each top-level module or package of hwcodesign: a module may import only modules of
#: a lower rank (or of its own package).  Ranks 0 to 2 are the shared helpers every stage may
#: use ("" is the package itself, for ``__version__``).
STAGE_RANK = {
    "": 0, "errors": 0,
    "_io": 1,
    "resources": 2, "bitwidth": 2, "config": 2, "codebook_fit": 2,
    "data": 3,
    "ert": 4, "cnn": 4,
    "quantize": 5,
    "emit": 6, "cost": 6,
    "verify": 7,
    "pipeline": 8,
    # the driver-state application measures a model; explore sits above it because a study
    # may optimise those figures (blink F1 on the synthetic split, hwcodesign.dsm.split)
    "dsm": 9,
    "explore": 10,
    "cli": 11, "__main__": 12,
}


def _module_imports() -> dict[str, set[str]]:
    """hwcodesign module -> the hwcodesign modules it imports anywhere in its body."""
    root = REPO / "hwcodesign"
    modules = {}
    for path in root.rglob("*.py"):
        parts = path.relative_to(REPO).with_suffix("").parts
        is_pkg = parts[-1] == "__init__"
        name = ".".join(parts[:-1] if is_pkg else parts)
        modules[name] = (path, name if is_pkg else ".".join(parts[:-1]))
    edges: dict[str, set[str]] = {name: set() for name in modules}
    for name, (path, package) in modules.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                candidates = [target] + [f"{target}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                candidates = [a.name for a in node.names]
            else:
                continue
            edges[name] |= {c for c in candidates if c in modules and c != name}
    return edges


def _stage(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_no_import_cycle_even_through_deferred_imports():
    edges = _module_imports()
    state: dict[str, int] = {}
    cycles = []

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(edges[node]):
            if state.get(nxt) == 1:
                cycles.append(path[path.index(nxt):] + [nxt] if nxt in path else [node, nxt])
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for node in sorted(edges):
        if node not in state:
            visit(node, [node])
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_stages_import_upstream_only():
    edges = _module_imports()
    unknown = sorted({_stage(m) for m in edges} - set(STAGE_RANK))
    assert not unknown, f"modules without a stage rank in STAGE_RANK: {unknown}"
    wrong = sorted(f"{a} -> {b}" for a, targets in edges.items() for b in targets
                   if _stage(a) != _stage(b) and STAGE_RANK[_stage(b)] >= STAGE_RANK[_stage(a)])
    assert not wrong, "imports against the stage order: " + ", ".join(wrong)


def test_no_function_over_100_lines():
    long = []
    for path in sorted((REPO / "hwcodesign").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = node.end_lineno - node.lineno + 1
                if lines > 100:
                    long.append(f"{path.relative_to(REPO)}:{node.lineno} {node.name} ({lines})")
    assert not long, "functions over 100 lines: " + ", ".join(long)
