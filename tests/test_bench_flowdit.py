"""benchmarks/bench_flowdit.py: rows picked by name, printed as measured, a checkpoint timed as deployed."""

from __future__ import annotations

import argparse
import json
import math

import pytest

from benchmarks import bench_flowdit
from lerobot_flowdit.configuration_flowdit import FlowDiTConfig
from tests.helpers import save_tiny_checkpoint

ROWS = ["open-fp32", "open-int8", "closed-fastest", "closed-112px", "deploy-closed", "flops", "error-encoder-int8",
        "commands-112px", "deploy-commands", "policy-open", "policy-closed", "policy-commands"]
DEPLOY = "deploy preset: small DiT, DINOv2-small-sized at 112 px, 1-step sampler, DiT int8, encoder int8"


def _table_rows(text: str) -> dict[str, list[str]]:
    """Markdown table lines of the output, label -> the other cells (headers and rules left out)."""
    lines = text.splitlines()
    rows = {}
    for line, following in zip(lines, [*lines[1:], ""], strict=True):
        if line.startswith("|") and not line.startswith("|---") and not following.startswith("|---"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            rows[cells[0]] = cells[1:]
    return rows


def test_bench_prints_the_requested_rows_with_finite_numbers(tiny_backbones, tmp_path, capsys):
    vision, text = tiny_backbones
    ckpt = save_tiny_checkpoint(tiny_backbones, tmp_path / "pretrained_model")
    code = bench_flowdit.main(["--rows", ",".join(ROWS[:4]), "--rows", ",".join(ROWS[4:]), "--policy", str(ckpt),
                               "--vision-backbone", str(vision), "--text-encoder", str(text), "--preset", "tiny",
                               "--frames", "9", "--steps", "1", "--device", "cpu"])
    out = capsys.readouterr().out
    assert code == 0
    rows = _table_rows(out)
    labels = {  # one printed line per requested row (flops: one per image size)
        "open-fp32": "open loop, fp32", "open-int8": "open loop, DiT int8 (dynamic quantization)",
        "closed-fastest": "closed loop, 1-step sampler, DiT and vision encoder int8",
        "closed-112px": "closed loop, 1-step sampler, fp32, DINOv2 at 112 px (trained so)",
        "flops": "fp32, 224 px", "error-encoder-int8": "vision encoder int8",
        "commands-112px": "1-step sampler, DINOv2 at 112 px (trained so)",
        "deploy-closed": f"{DEPLOY}, closed loop, live frame through the flow CNN and thumbnails",
        "deploy-commands": DEPLOY,
        "policy-open": "checkpoint, open loop (cached reference features), pre/post-processors included",
        "policy-closed": "checkpoint, closed loop (a live frame every step), pre/post-processors included",
        "policy-commands": "checkpoint (9 commands), pre/post-processors included",
    }
    assert set(rows) == {*labels.values(), "fp32, 112 px"}, out
    for label, cells in rows.items():
        numbers = [float(c) for c in cells if c not in ("-", "open", "closed")]
        assert numbers and all(math.isfinite(x) for x in numbers), (label, cells)
    assert "checkpoint " + str(ckpt) + ": preset tiny" in out  # the checkpoint's own settings are named
    assert out.index("| control step |") < out.index("| DINOv2 forward") < out.index("| against fp32") \
        < out.index("-frame video ->")  # tables in order, each header once
    assert out.count("| control step |") == 1


def test_unknown_row_names_the_valid_ones(capsys):
    with pytest.raises(SystemExit) as err:
        bench_flowdit.main(["--rows", "open-fp32,bogus-row"])
    assert err.value.code == 2
    message = capsys.readouterr().err
    assert "bogus-row" in message
    for name in ("open-fp32", "closed-fastest", "policy-open", "commands-fp32", "profile-dit"):
        assert name in message


def test_checkpoint_rows_need_a_checkpoint(capsys):
    with pytest.raises(SystemExit):
        bench_flowdit.main(["--rows", "policy-open"])
    assert "policy-open (needs --policy CKPT)" in capsys.readouterr().err


def test_the_slow_rows_are_opt_in_and_listed_in_help(capsys):
    args = argparse.Namespace(rows=None, policy=None, device="cpu", all_precisions=False, no_compile=False)
    defaults = {r.name for r in bench_flowdit.select_rows(argparse.ArgumentParser(), args)}
    for slow in ("open-no-cache", "open-compile", "commands-fp32", "commands-1step", "commands-1step-low",
                 "commands-112px", "profile-dinov2", "profile-dit"):
        assert slow not in defaults
    assert {"open-fp32", "closed-fp32", "closed-fastest", "deploy-open", "deploy-closed", "deploy-commands"} <= defaults
    assert not any(name.startswith("policy-") for name in defaults)
    with pytest.raises(SystemExit):
        bench_flowdit.main(["--help"])
    helptext = capsys.readouterr().out
    for row in bench_flowdit.ROWS:
        assert row.name in helptext


def test_deploy_settings_are_the_recipes_inference_fields():
    preset, cpu = bench_flowdit.deploy_settings("cpu")
    policy = json.loads(bench_flowdit.DEPLOY_RECIPE.read_text())["policy"]
    assert preset == policy["model_preset"] and policy["vision_backbone"] == "facebook/dinov2-small"
    assert cpu == {k: policy[k] for k in bench_flowdit.DEPLOY_FIELDS}
    assert cpu["num_inference_steps"] == 1 and cpu["inference_dtype"] == cpu["encoder_dtype"] == "int8"
    _, gpu = bench_flowdit.deploy_settings("cuda")  # dynamic int8 is CPU-only: a GPU runs the preset in bf16
    assert gpu["inference_dtype"] == gpu["encoder_dtype"] == "bfloat16"
    FlowDiTConfig(**{k: v for k, v in policy.items() if k != "type"})  # the recipe is a valid config


def test_deploy_profile_times_each_part(tiny_backbones, capsys):
    _, text = tiny_backbones
    assert bench_flowdit.main(["--rows", "profile-deploy", "--text-encoder", str(text), "--frames", "9",
                               "--device", "cpu"]) == 0
    rows = _table_rows(capsys.readouterr().out)
    assert len(rows) == 6 and all(label.startswith("deploy") for label in rows)
    assert all(math.isfinite(float(cells[0])) and float(cells[0]) > 0 for cells in rows.values())
