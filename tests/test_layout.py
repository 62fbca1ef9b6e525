"""The package layout's one-way arrows: the world imports neither stage, and the stages import each other not."""

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("actionnav", "lerobot_flowdit", "stage1_agent", "lerobot_policy_flowdit")
# What each package may import of the others: the world nothing, each stage the world, the plugin everything.
ALLOWED = {
    "actionnav": set(),
    "lerobot_flowdit": {"actionnav"},
    "stage1_agent": {"actionnav"},
    "lerobot_policy_flowdit": {"actionnav", "lerobot_flowdit", "stage1_agent"},
}


def _imported_packages(path: Path) -> set[str]:
    """Our top-level packages that a module imports, anywhere in it (lazy imports inside functions too)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names & set(PACKAGES)


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imported_modules(path: Path, root: Path, known: set[str]) -> set[str]:
    """The modules of `known` that a module imports, anywhere in it (lazy and TYPE_CHECKING imports too).

    `from pkg import name` counts as an import of `pkg.name` where that is a module, else of `pkg`.
    """
    name = _module_name(path, root)
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolved against the importing module's package
                base = ".".join(package[: len(package) - node.level + 1] + ([node.module] if node.module else []))
            targets = [base, *(f"{base}.{alias.name}" for alias in node.names)]
        else:
            continue
        for target in targets:
            while target and target not in known:
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def import_cycles(package: str, root: Path = ROOT) -> list[list[str]]:
    """Circles of imports among a package's modules (strongly connected components of more than one module)."""
    graph = {_module_name(path, root): path for path in sorted((root / package).rglob("*.py"))}
    graph = {module: _imported_modules(path, root, set(graph)) for module, path in graph.items()}
    order: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(module: str) -> None:  # Tarjan's algorithm
        order[module] = low[module] = len(order)
        stack.append(module)
        for other in graph[module]:
            if other not in order:
                visit(other)
                low[module] = min(low[module], low[other])
            elif other in stack:
                low[module] = min(low[module], order[other])
        if low[module] == order[module]:
            component = []
            while not component or component[-1] != module:
                component.append(stack.pop())
            if len(component) > 1:
                cycles.append(sorted(component))

    for module in graph:
        if module not in order:
            visit(module)
    return cycles


def test_import_cycles_are_found(tmp_path):
    """The circle check sees an import under TYPE_CHECKING, one inside a function and relative ones."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.b import B\n")
    (pkg / "b.py").write_text("def f():\n    from pkg import a\n")
    (pkg / "c.py").write_text("from . import a\n")  # c -> a only: no circle
    (pkg / "d.py").write_text("from .e import x\n")
    (pkg / "e.py").write_text("import pkg.d\n")
    assert sorted(import_cycles("pkg", tmp_path)) == [["pkg.a", "pkg.b"], ["pkg.d", "pkg.e"]]


@pytest.mark.parametrize("package", PACKAGES)
def test_no_import_circles(package):
    """Dependencies between a package's modules run one way (e.g. modeling_flowdit imports distill, not back)."""
    assert not import_cycles(package), f"import circles in {package} (break them, e.g. with a module both import)"


@pytest.mark.parametrize("package", PACKAGES)
def test_imports_follow_the_layout(package):
    wrong = {str(path.relative_to(ROOT)): sorted(found - ALLOWED[package] - {package})
             for path in sorted((ROOT / package).rglob("*.py"))
             if (found := _imported_packages(path)) - ALLOWED[package] - {package}}
    assert not wrong, f"{package} must not import these (see README, Layout): {wrong}"


def test_the_world_loads_without_either_stage():
    """Importing the whole world (envs, datasets, reference policies) pulls in no policy or agent code."""
    code = ("import sys, actionnav.envs, actionnav.envs.rehearsal, actionnav.datasets.build_sim, "
            "actionnav.datasets.convert_humanoid, actionnav.nav_replay.modeling_nav_replay; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('lerobot_flowdit', 'stage1_agent', 'lerobot_policy_flowdit')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]", out.stdout


def test_tests_write_no_hugging_face_cache_of_the_user():
    import tempfile

    from huggingface_hub import constants as hub
    from lerobot.utils.constants import HF_LEROBOT_HOME

    scratch = Path(tempfile.gettempdir()).resolve()
    for path in (os.environ["HF_HOME"], hub.HF_HOME, hub.HF_HUB_CACHE, HF_LEROBOT_HOME):
        assert scratch in Path(path).resolve().parents, path
