"""Offline backends on real inputs: procedural photos, the ego-motion warp, the metric judge on clips it
did not generate (a pure zoom and independent MuJoCo renders), the template prompter, the intent parser."""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
import pytest

from stage1_agent.evaluators.metric import MetricEvaluator
from stage1_agent.generators.egomotion import EgoMotionGenerator
from stage1_agent.intent import parse_instruction
from stage1_agent.memory import LongTermMemory, MemoryView, ShortTermMemory, load_rules
from stage1_agent.records import MotionPlan, Prompt, Task, Video
from stage1_agent.synthetic import render_room, zoom_clip
from stage1_agent.vlms.template import TemplatePrompter


@pytest.fixture(scope="module")
def room() -> np.ndarray:
    return render_room(3)


def _memory() -> MemoryView:
    return MemoryView(load_rules(), LongTermMemory(None), ShortTermMemory())


def _judge(instruction: str, frames: np.ndarray, embodiment: str = "g1", fps: int = 10):
    task = Task("j", instruction, embodiment, image=frames[0])
    return MetricEvaluator().evaluate(task, Video(frames, fps, "external"), Prompt(""))


def test_intent_parser_reads_direction_turns_and_stops():
    assert parse_instruction("Turn left 90 degrees").turn_sign == 1
    assert parse_instruction("Rotate right until you face the door").turn_sign == -1
    assert parse_instruction("Rotate right until you face the door").forward == 0
    i = parse_instruction("Go around the pallet on the right and stop on the other side")
    assert i.avoid and i.turn_sign == 0 and i.stop
    assert parse_instruction("Back up two meters").forward == -1
    assert parse_instruction("Walk forward 3 m").distance_m == 3.0


@pytest.mark.parametrize("text", ["Do not move.", "Stay where you are", "stay put", "Wait here", "Halt!",
                                  "Don’t go anywhere", "Never move forward"])
def test_stay_and_negated_motion_ask_for_no_motion(text):
    i = parse_instruction(text)
    assert i.stay and i.understood and not i.moves and i.forward == 0 and i.turn_sign == 0 and i.kind == "stay"


@pytest.mark.parametrize(("text", "forward", "turn"), [
    ("Don't turn left, turn right in place", 0, -1), ("Walk forward and do not turn", 1, 0),
    ("Go forward, not left", 1, 0), ("Walk to the door without stopping, do not turn right", 1, 0),
])
def test_negated_clauses_are_dropped_not_obeyed(text, forward, turn):
    i = parse_instruction(text)
    assert (i.forward, i.turn_sign, i.stay) == (forward, turn, False)


@pytest.mark.parametrize("text", ["Geh geradeaus zur Tür", "avanza hacia la puerta", "前进到门口", "qwerty zxcv"])
def test_text_the_parser_cannot_read_is_not_a_default_route(text):
    i = parse_instruction(text)
    assert not i.understood and not i.moves and i.forward == 0 and i.kind == "unknown"


def test_a_stay_instruction_accepts_a_still_clip_and_rejects_motion(room):
    still = np.repeat(room[None], 30, axis=0)
    assert _judge("Stay where you are", still).scores.mean >= 80
    forward = EgoMotionGenerator().generate(Task("e", "Walk forward", "g1", image=room),
                                            Prompt("x", motion=MotionPlan(distance_m=3.0)), seed=0)
    ev = _judge("Do not move", forward.frames)
    assert ev.scores.PA < 80 and "unwanted_translation" in ev.critique.failure_modes


def test_template_prompt_describes_only_ego_motion(room):
    task = Task("p", "Walk forward and turn right at the end", "g1", image=room)
    p = TemplatePrompter().build_prompt(task, "egomotion", _memory())
    assert p.motion.turn_deg < 0 and p.motion.forward > 0 and p.motion.stop
    assert "right" in p.text and "first frame" in p.text
    for scene_word in ("door", "shelf", "table", "room", "wall"):
        assert scene_word not in p.text.lower()


def test_egomotion_generator_follows_the_plan_with_parallax(room):
    gen = EgoMotionGenerator()
    task = Task("e", "Walk forward", "g1", image=room)
    video = gen.generate(task, Prompt("x", motion=MotionPlan(distance_m=3.0)), seed=0)
    assert video.frames.dtype == np.uint8 and video.frames.shape[1:] == room.shape
    assert np.array_equal(video.frames[0], room) or np.abs(video.frames[0].astype(int) - room).mean() < 3
    ev = MetricEvaluator().evaluate(task, video, Prompt(""))
    spread = ev.critique.measurements["expansion_spread"]
    assert spread is not None and spread > 0.6, "forward ego-motion must show parallax, not a zoom"
    assert ev.scores.mean >= 80


def test_judge_is_not_fooled_by_a_zoom(room):
    ev = _judge("Walk forward and stop", zoom_clip(room, 40))
    assert "zoom_no_parallax" in ev.critique.failure_modes
    assert ev.scores.PP < 70


@pytest.mark.parametrize("sign", [1, -1])
def test_judge_scores_wrong_turn_low_and_right_turn_high_on_warped_photos(room, sign):
    gen = EgoMotionGenerator()
    task = Task("e", "Turn left 90 degrees" if sign > 0 else "Turn right 90 degrees", "g1", image=room)
    right = gen.generate(task, Prompt("", motion=MotionPlan(forward=0, turn_deg=90 * sign, turn_phase="throughout")), seed=0)
    wrong = gen.generate(task, Prompt("", motion=MotionPlan(forward=0, turn_deg=-90 * sign, turn_phase="throughout")), seed=0)
    judge = MetricEvaluator()
    good, bad = judge.evaluate(task, right, Prompt("")), judge.evaluate(task, wrong, Prompt(""))
    assert good.scores.PA >= 90 and bad.scores.PA <= 40
    assert "wrong_turn" in bad.critique.failure_modes


def _mujoco_clip(motion: str, frames: int = 30, size: int = 112) -> np.ndarray:
    """A clip the judge's generator never made: a textured MuJoCo room seen by a moving camera."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    mujoco = pytest.importorskip("mujoco")
    boxes = "".join(
        f'<geom type="box" pos="{x} {y} {z}" size="{s} {s} {z}" material="m{i % 3}"/>'
        for i, (x, y, z, s) in enumerate([(4, 1.2, 0.5, 0.3), (5, -1.0, 0.8, 0.4), (7, 0.3, 0.4, 0.3), (2.5, -1.6, 0.6, 0.25),
                                          (1.0, 2.5, 0.7, 0.3), (-1.5, 2.0, 0.5, 0.4), (0.5, -2.6, 0.9, 0.3), (-2.5, -1.5, 0.6, 0.3)])
    )
    xml = f"""<mujoco><visual><global fovy="75"/></visual><asset>
      <texture name="grid" type="2d" builtin="checker" rgb1=".25 .25 .3" rgb2=".7 .7 .65" width="256" height="256"/>
      <texture name="t0" type="2d" builtin="checker" rgb1=".8 .2 .2" rgb2=".9 .8 .3" width="64" height="64"/>
      <texture name="t1" type="2d" builtin="checker" rgb1=".2 .6 .3" rgb2=".1 .1 .5" width="64" height="64"/>
      <texture name="t2" type="2d" builtin="gradient" rgb1=".9 .9 .9" rgb2=".2 .3 .6" width="64" height="64"/>
      <material name="floor" texture="grid" texrepeat="8 8"/><material name="m0" texture="t0" texrepeat="2 2"/>
      <material name="m1" texture="t1" texrepeat="3 3"/><material name="m2" texture="t2"/>
      <material name="wall" texture="t1" texrepeat="6 2"/></asset>
      <worldbody><light pos="0 0 4" dir="0 0 -1" diffuse=".9 .9 .9"/><light pos="4 0 3" dir="0 0 -1"/>
      <geom type="plane" size="10 10 .1" material="floor"/>
      <geom type="box" pos="9 0 1.5" size=".1 6 1.5" material="wall"/><geom type="box" pos="-6 0 1.5" size=".1 6 1.5" material="wall"/>
      <geom type="box" pos="1.5 4 1.5" size="7.5 .1 1.5" material="m2"/><geom type="box" pos="1.5 -4 1.5" size="7.5 .1 1.5" material="m2"/>
      {boxes}</worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    renderer = mujoco.Renderer(model, size, size)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    out = []
    for k in range(frames):
        t = k / (frames - 1)
        move = min(1.0, t / 0.8)  # moves for 80% of the clip, then holds still
        yaw = {"left": 90.0 * move, "right": -90.0 * move}.get(motion, 0.0)
        x = 3.0 * move if motion == "forward" else 0.0
        # MuJoCo's free camera looks from lookat back along azimuth; place lookat 1 m ahead of the eye.
        cam.azimuth, cam.elevation, cam.distance = yaw, 0.0, 1.0
        eye = np.array([x, 0.0, 1.2])
        cam.lookat[:] = eye + np.array([np.cos(np.deg2rad(yaw)), np.sin(np.deg2rad(yaw)), 0.0])
        renderer.update_scene(data, camera=cam)
        out.append(renderer.render().copy())
    renderer.close()
    return np.stack(out)


@pytest.mark.parametrize("asked,shown,ok", [("left", "left", True), ("left", "right", False), ("right", "right", True), ("right", "left", False)])
def test_judge_on_independent_mujoco_renders_turning(asked, shown, ok):
    ev = _judge(f"Stay in place and turn {asked} 90 degrees", _mujoco_clip(shown))
    if ok:
        assert ev.scores.PA >= 85, ev.critique.notes
    else:
        assert ev.scores.PA <= 40 and "wrong_turn" in ev.critique.failure_modes


def test_judge_on_independent_mujoco_render_forward_has_parallax():
    ev = _judge("Walk forward three meters and stop", _mujoco_clip("forward"))
    assert "zoom_no_parallax" not in ev.critique.failure_modes and "wrong_direction" not in ev.critique.failure_modes
    assert ev.scores.mean >= 80, ev.critique.notes
    reversed_clip = _mujoco_clip("forward")[::-1]
    assert "wrong_direction" in _judge("Walk forward three meters", reversed_clip).critique.failure_modes


def test_judge_flags_no_stop_and_flicker(room):
    gen = EgoMotionGenerator()
    task = Task("e", "Walk forward and stop", "g1", image=room)
    moving = gen.generate(task, Prompt("", motion=MotionPlan(stop=False)), seed=0)
    assert "no_stop" in MetricEvaluator().evaluate(task, moving, Prompt("")).critique.failure_modes
    video = gen.generate(task, Prompt("", motion=MotionPlan()), seed=0)
    flick = video.frames.astype(np.int16) + (np.arange(len(video.frames)) % 2 * 40 - 20)[:, None, None, None]
    ev = MetricEvaluator().evaluate(task, replace(video, frames=np.clip(flick, 0, 255).astype(np.uint8)), Prompt(""))
    assert "flicker" in ev.critique.failure_modes and ev.scores.VQ < 80


def test_wheeled_sideways_motion_is_implausible(room):
    gen = EgoMotionGenerator()
    task = Task("w", "Drive forward", "wheeled", image=room)
    side = gen.generate(replace(task, embodiment="g1"), Prompt("", motion=MotionPlan(forward=0.2, lateral=1.0, distance_m=2)), seed=0)
    ev = MetricEvaluator().evaluate(task, side, Prompt(""))
    assert "nonholonomic_violation" in ev.critique.failure_modes
