"""qwen3-vl prompter and cosmos-reason1 judge end to end on tiny random models (`stage1_agent.tiny_models`).

No checkpoint can be downloaded, so each test builds a random model from its config class, a word-level
tokenizer holding the Qwen chat/vision special tokens, and the real processor classes, saves them to
tmp_path and points the backend at that folder: the backend's own `from_pretrained` path is exercised.
Random weights write garbage, so the tests assert bounded retries and a "missing" verdict, never a score.
"""

from __future__ import annotations

import numpy as np
import pytest

from stage1_agent.replies import parse_judge_reply

pytest.importorskip("transformers")
pytest.importorskip("torchvision")

from stage1_agent.tiny_models import save_tiny_qwen2_5_vl, save_tiny_qwen3_vl  # noqa: E402

def _task(image: bool = True):
    from stage1_agent.records import Task

    img = np.random.default_rng(0).integers(0, 255, (64, 64, 3), dtype=np.uint8) if image else None
    return Task(task_id="t0", instruction="Walk forward and turn left at the end", embodiment="g1", image=img)


def _memory():
    from stage1_agent.memory import LongTermMemory, MemoryView, ShortTermMemory, load_rules

    return MemoryView(rules=load_rules(), long_term=LongTermMemory(None), short_term=ShortTermMemory())


def test_qwen3_vl_prompter_runs_retries_and_fails_clearly_on_garbage(tmp_path):
    from stage1_agent.openai_client import ModelReplyError
    from stage1_agent.vlms.qwen3_vl import Qwen3VLPrompter

    save_tiny_qwen3_vl(tmp_path / "qwen3vl")
    vlm = Qwen3VLPrompter(model_id=str(tmp_path / "qwen3vl"), device="cpu", dtype="float32", max_new_tokens=6, retries=1)
    calls = []
    real = vlm.reply
    follow_ups = []
    vlm.reply = lambda text, images, follow_up=(): (calls.append(len(images)), follow_ups.append(list(follow_up)))[0] \
        or real(text, images, follow_up)  # type: ignore[method-assign]
    with pytest.raises(ModelReplyError, match="no valid prompt JSON after 2 tries"):
        vlm.build_prompt(_task(), "wan2.2", _memory())
    assert calls == [1, 1]  # bounded: 1 try + 1 retry, the first image shown each time
    # The retry shows the model its reply and what was wrong with it (greedy decoding would repeat itself).
    assert follow_ups[0] == [] and [m["role"] for m in follow_ups[1]] == ["assistant", "user"]
    assert "could not be used" in follow_ups[1][1]["content"]
    assert type(vlm._model).__name__ == "Qwen3VLForConditionalGeneration"


def test_cosmos_reason1_judge_reports_missing_not_a_score_on_garbage(tmp_path):
    from stage1_agent.evaluators.cosmos_reason1 import CosmosReason1Evaluator
    from stage1_agent.loop import ImaginationLoop, LoopConfig
    from stage1_agent.records import Prompt, Video

    save_tiny_qwen2_5_vl(tmp_path / "cosmos")
    judge = CosmosReason1Evaluator(model_id=str(tmp_path / "cosmos"), device="cpu", dtype="float32", frames=4, max_new_tokens=6)
    frames = np.random.default_rng(1).integers(0, 255, (9, 56, 56, 3), dtype=np.uint8)
    video = Video(frames=frames, fps=10, generator="egomotion")
    ev = judge.evaluate(_task(), video, Prompt("walk"))
    assert ev.scores is None and ev.missing and ev.critique.failure_modes == ["evaluator_missing"]
    assert type(judge._model).__name__ == "Qwen2_5_VLForConditionalGeneration"
    # The video processor is told the sampled frames' real rate (4 of 9 frames at 10 fps: 4.44 fps).
    seen = []
    processor = judge._processor
    judge._processor = type("Spy", (), {"__getattr__": lambda s, k: getattr(processor, k),
                                        "__call__": lambda s, **kw: seen.append(kw) or processor(**kw)})()
    judge.evaluate(_task(), video, Prompt("walk"))
    judge._processor = processor
    assert seen[0]["video_metadata"][0]["fps"] == pytest.approx(10 * 4 / 9)

    # Inside the loop: the judge is asked again a bounded number of times, and no score is invented.
    count = []
    real = judge.evaluate
    judge.evaluate = lambda *a: count.append(1) or real(*a)  # type: ignore[method-assign]
    loop = ImaginationLoop({"egomotion": object()}, object(), judge, object(), config=LoopConfig(evaluator_retries=1))
    assert loop._evaluate(_task(), video, Prompt("walk")).scores is None
    assert len(count) == 2


@pytest.mark.parametrize("reply, expected", [
    ('<think>looks fine</think><answer>{"PA": 85, "PP": 90, "VQ": "88/100", "failure_modes": ["near collision"]}</answer>',
     (85.0, 90.0, 88.0)),
    ("<think>x</think><answer>PA: 70\nPP = 60\nVQ: 95</answer>", (70.0, 60.0, 95.0)),
    ('{"PA": 10, "PP": 20, "VQ": 30}', (10.0, 20.0, 30.0)),
])
def test_judge_parser_reads_well_formed_replies(reply, expected):
    ev = parse_judge_reply(reply)
    assert ev.scores is not None and (ev.scores.PA, ev.scores.PP, ev.scores.VQ) == expected


@pytest.mark.parametrize("reply", [
    "", "<think>PA: 90 PP: 90 VQ: 90</think><answer>I am not sure</answer>", '<answer>{"PA": 150, "PP": 90, "VQ": 90}</answer>',
    '<answer>{"PA": 80, "PP": 90}</answer>', '<answer>{"PA": true, "PP": 90, "VQ": 90}</answer>', "garbage tokens )( {",
])
def test_judge_parser_reports_malformed_replies_as_missing(reply):
    ev = parse_judge_reply(reply)
    assert ev.scores is None and ev.critique.failure_modes == ["evaluator_missing"]
