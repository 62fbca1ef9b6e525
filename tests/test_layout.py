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
