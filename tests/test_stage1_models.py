"""Model-backed backends end to end on tiny random models built here from config classes, saved to a
temp dir and loaded back through the same `from_pretrained`-by-name code path the real models use."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from stage1_agent.tiny_models import save_tiny_ltx, save_tiny_wan  # noqa: E402


def test_wan_generator_end_to_end_on_a_tiny_pipeline(tmp_path):
    from stage1_agent.generators.wan import WanGenerator
    from stage1_agent.records import Prompt, Task
    from stage1_agent.synthetic import render_room

    model_dir = save_tiny_wan(tmp_path)
    gen = WanGenerator(model_id=str(model_dir), num_frames=7, fps=24, height=40, width=40, num_inference_steps=2,
                       device="cpu", max_sequence_length=16)
    assert gen.num_frames % 4 == 1 and gen.height % 32 == 0
    task = Task("w", "Walk forward", "g1", image=render_room(0, (64, 64)))
    video = gen.generate(task, Prompt("the camera walks forward", negative="flicker"), seed=0)
    assert video.frames.dtype == np.uint8 and video.frames.shape == (gen.num_frames, gen.height, gen.width, 3)
    again = gen.generate(task, Prompt("the camera walks forward", negative="flicker"), seed=0)
    assert np.array_equal(video.frames, again.frames)  # seeded
    assert video.info["conditioned_on"] == ["first_image"]
    # A TI2V pipeline (expand_timesteps) ignores last_image: a goal-image task is not routed to it, never dropped.
    goal_task = Task("g", "Walk to the door", "g1", image=render_room(0, (64, 64)), goal_image=render_room(3, (64, 64)))
    assert gen.first_frame_only and not gen.supports(goal_task)
    with pytest.raises(ValueError, match="ignore the goal image"):
        gen.generate(goal_task, Prompt("walk"), seed=0)


def test_ltx_generator_keyframe_interpolation_on_a_tiny_pipeline(tmp_path):
    from stage1_agent.generators.ltx import LTXGenerator
    from stage1_agent.records import Prompt, Task
    from stage1_agent.synthetic import render_room

    gen = LTXGenerator(model_id=str(save_tiny_ltx(tmp_path)), num_frames=10, height=40, width=40, num_inference_steps=2,
                       device="cpu", max_sequence_length=16)
    assert gen.num_frames == 9 and (gen.height, gen.width) == (32, 32)
    task = Task("d", "Fly forward", "drone", image=render_room(1, (64, 64)), goal_image=render_room(2, (64, 64)))
    video = gen.generate(task, Prompt("the camera flies forward"), seed=0)  # no "mu must be passed"
    assert video.frames.shape == (9, 32, 32, 3) and video.info["keyframes"] == 2
    assert video.info["conditioned_on"] == ["first_image", "goal_image"]
    assert not gen.pipeline().scheduler.config.use_dynamic_shifting
