"""`action-agent demo --quick`: the README's main command end to end, then a rerun that skips every step."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from actionnav.envs.tasks import suite_categories


def _demo(out: Path) -> dict:
    cli = Path(sys.executable).with_name("action-agent")
    subprocess.run([str(cli), "demo", "--quick", "--out", str(out)], check=True, capture_output=True, text=True,
                   timeout=900)
    return json.loads((out / "results.json").read_text())


@pytest.mark.slow
def test_quick_demo_runs_every_step_and_resumes(tmp_path):
    out = tmp_path / "demo"
    first = _demo(out)
    assert set(first["timings_s"]) == {"dataset", "train", "stage1", "eval", "run"}
    assert first["dataset"]["episodes"] == first["sizes"]["episodes"]
    for mode in ("open_loop", "closed_loop"):
        all_tasks = first[mode]["g1/all"]
        assert all_tasks["n_episodes"] == len(suite_categories("g1")) * first["sizes"]["eval_tasks"]
        assert 0.0 <= all_tasks["SR"] <= 100.0
    assert Path(first["rerun"]).stat().st_size > 0 and Path(first["rerun_frames"]).stat().st_size > 0

    again = _demo(out)  # every step finished: nothing runs again, the same numbers come back
    assert again["timings_s"] == {}
    assert again["open_loop"] == first["open_loop"] and again["closed_loop"] == first["closed_loop"]
