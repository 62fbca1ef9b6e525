"""OpenAI-compatible backends against a local HTTP server (127.0.0.1, started per test, bounded)."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest

from stage1_agent.evaluators.openai import OpenAIEvaluator
from stage1_agent.memory import LongTermMemory, MemoryView, ShortTermMemory, load_rules
from stage1_agent.openai_client import ModelReplyError
from stage1_agent.orchestrators.openai import OpenAIOrchestrator
from stage1_agent.records import Critique, Evaluation, Prompt, Scores, Task, Video
from stage1_agent.replies import parse_judge_reply
from stage1_agent.vlms.openai import OpenAIPrompter

SECRET = "sk-test-secret-123"


class _Server:
    def __init__(self, replies: list[str]) -> None:
        self.replies = list(replies)
        self.requests: list[dict] = []
        self.auth: list[str] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                outer.requests.append(body)
                outer.auth.append(self.headers.get("Authorization", ""))
                reply = outer.replies.pop(0) if outer.replies else "no more replies"
                status, headers, data = reply if isinstance(reply, tuple) else (200, {}, None)
                if data is None:
                    data = json.dumps({"choices": [{"message": {"role": "assistant", "content": reply}}]}).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(headers.pop("Content-Length", len(data))))
                for key, value in headers.items():
                    self.send_header(key, value)
                self.end_headers()
                self.wfile.write(data)

            def log_message(self, *args) -> None:
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.timeout = 5
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"


@pytest.fixture
def server(monkeypatch) -> Iterator[_Server]:
    srv = _Server([])
    srv.thread.start()
    monkeypatch.setenv("ACTION_AGENT_OPENAI_BASE_URL", srv.url)
    monkeypatch.setenv("ACTION_AGENT_OPENAI_MODEL", "local-test")
    monkeypatch.setenv("ACTION_AGENT_OPENAI_API_KEY", SECRET)
    yield srv
    srv.httpd.shutdown()
    srv.httpd.server_close()
    srv.thread.join(5)


def _task() -> Task:
    return Task("o", "Turn left 90 degrees", "g1", image=np.full((32, 32, 3), 100, np.uint8))


def _memory() -> MemoryView:
    return MemoryView(load_rules(), LongTermMemory(None), ShortTermMemory())


def test_prompter_parses_validated_json_and_retries(server):
    server.replies = [
        "Sure! here is the prompt",  # not JSON -> retried
        '{"prompt": "x", "motion": {"turn_deg": 999}}',  # out of range -> retried
        '```json\n{"prompt": "The camera yaws left 90 degrees and stops.", "negative_prompt": "flicker", '
        '"motion": {"forward": 0, "turn_deg": 90, "turn_phase": "throughout", "stop": true}}\n```',
    ]
    p = OpenAIPrompter().build_prompt(_task(), "egomotion", _memory())
    assert p.motion.turn_deg == 90 and p.motion.forward == 0 and p.negative == "flicker"
    assert len(server.requests) == 3
    assert server.auth[0] == f"Bearer {SECRET}"
    content = server.requests[0]["messages"][0]["content"]
    assert any(part.get("type") == "image_url" for part in content)
    assert "rules" in content[0]["text"].lower() or "Bottleneck" in content[0]["text"]


def test_prompter_fails_clearly_after_bounded_retries_without_leaking_key(server):
    server.replies = ["nope"] * 5
    with pytest.raises(ModelReplyError) as err:
        OpenAIPrompter(retries=1).build_prompt(_task(), "egomotion", _memory())
    assert SECRET not in str(err.value) and SECRET not in repr(OpenAIPrompter().endpoint)
    assert len(server.requests) == 2


def test_credentials_in_the_base_url_never_reach_a_message() -> None:
    from stage1_agent.openai_client import OpenAIEndpoint, chat, redact_url

    assert redact_url(f"https://user:{SECRET}@llm.example.com:8443/v1?api-key={SECRET}&x=1") == \
        "https://***@llm.example.com:8443/v1?api-key=***&x=1"
    endpoint = OpenAIEndpoint(f"http://bob:{SECRET}@127.0.0.1:9/v1", "m", timeout_s=2)  # port 9: refused
    with pytest.raises(ModelReplyError) as err:
        chat(endpoint, [{"role": "user", "content": "hi"}])
    assert SECRET not in str(err.value) and "***@127.0.0.1:9" in str(err.value)
    assert SECRET not in repr(endpoint)


def test_evaluator_reads_think_answer_and_marks_garbage_missing(server):
    server.replies = [
        "<think>the camera turns left smoothly</think><answer>{\"PA\": 91, \"PP\": 84, \"VQ\": 77, "
        "\"failure_modes\": [\"flicker\", \"made_up_mode\"], \"critique\": \"slight flicker\"}</answer>",
        "<think>hmm</think><answer>looks fine to me</answer>",
    ]
    video = Video(np.zeros((12, 32, 32, 3), np.uint8), 10, "x")
    ev = OpenAIEvaluator(frames=4).evaluate(_task(), video, Prompt(""))
    assert ev.scores == Scores(91.0, 84.0, 77.0) and ev.critique.failure_modes == ["flicker"]
    images = [p for p in server.requests[0]["messages"][0]["content"] if p.get("type") == "image_url"]
    assert len(images) == 4
    missing = OpenAIEvaluator().evaluate(_task(), video, Prompt(""))
    assert missing.missing and missing.scores is None


def test_orchestrator_choice_must_be_an_offered_option(server):
    server.replies = ['{"refinement": "rm -rf /"}', '{"refinement": "fix_turn_direction", "reason": "wrong side"}']
    ev = Evaluation(Scores(30, 90, 90), Critique(["wrong_turn"]))
    prompt = Prompt("x", generator="egomotion")
    out = OpenAIOrchestrator().refine(_task(), prompt, "PA", ev, _memory(), ("egomotion",))
    assert out is not None and out[1] == "fix_turn_direction" and out[0].motion.turn_deg == 90
    assert len(server.requests) == 2


@pytest.mark.parametrize("text,expected", [
    ("<answer>{\"PA\": 80, \"PP\": 70, \"VQ\": 60}</answer>", (80, 70, 60)),
    ("<think>x</think>\nPA: 85\nPP: 75\nVQ = 65", (85, 75, 65)),
    ("<answer>{\"PA\": \"90/100\", \"PP\": 88, \"VQ\": 70}", (90, 88, 70)),
    ("<answer>{\"PA\": 120, \"PP\": 88, \"VQ\": 70}</answer>", None),
    ("<answer>{\"PA\": 80, \"PP\": 88}</answer>", None),
    ("", None),
])
def test_judge_parser_is_tolerant_but_never_invents_scores(text, expected):
    ev = parse_judge_reply(text)
    if expected is None:
        assert ev.missing
    else:
        assert ev.scores.as_dict() == dict(zip(("PA", "PP", "VQ"), map(float, expected), strict=True))


def _ok(text: str) -> bytes:
    return json.dumps({"choices": [{"message": {"role": "assistant", "content": text}}]}).encode()


JUDGE_OK = '{"PA": 90, "PP": 80, "VQ": 85, "failure_modes": [], "critique": "fine"}'


def test_rate_limits_server_errors_and_cut_bodies_are_retried_with_backoff(server, monkeypatch):
    from stage1_agent import openai_client
    from stage1_agent.openai_client import OpenAIEndpoint, chat

    waits: list[float] = []
    monkeypatch.setattr(openai_client, "_sleep", waits.append)
    server.replies = [(429, {"Retry-After": "7"}, b"{}"), (503, {}, b"{}"),
                      (200, {"Content-Length": "500"}, _ok("cut")),  # IncompleteRead: fewer bytes than promised
                      (200, {}, _ok("done"))]
    assert chat(OpenAIEndpoint.from_env(), [{"role": "user", "content": "hi"}]) == "done"
    assert len(server.requests) == 4 and waits == [7.0, 2.0, 4.0]  # Retry-After honoured, then doubling
    server.replies = [(400, {}, b"{}")]
    with pytest.raises(ModelReplyError, match="HTTP 400"):  # a client error is not retried
        chat(OpenAIEndpoint.from_env(), [{"role": "user", "content": "hi"}])
    assert len(server.requests) == 5
    server.replies = [(503, {}, b"{}")] * 3
    with pytest.raises(ModelReplyError, match="failed after 3 tries") as err:
        chat(OpenAIEndpoint.from_env(retries=2), [{"role": "user", "content": "hi"}])
    assert SECRET not in str(err.value)


def test_non_utf8_bodies_and_the_timeout_setting(server, monkeypatch):
    from stage1_agent.openai_client import OpenAIEndpoint, chat

    server.replies = [(200, {}, b"\xff\xfe not text")]
    with pytest.raises(ModelReplyError, match="not UTF-8"):
        chat(OpenAIEndpoint.from_env(), [{"role": "user", "content": "hi"}])
    monkeypatch.setenv("ACTION_AGENT_OPENAI_TIMEOUT_S", "7.5")
    monkeypatch.setenv("ACTION_AGENT_OPENAI_RETRIES", "1")
    endpoint = OpenAIEndpoint.from_env()
    assert (endpoint.timeout_s, endpoint.retries) == (7.5, 1)
    monkeypatch.setenv("ACTION_AGENT_OPENAI_TIMEOUT_S", "soon")
    with pytest.raises(ValueError, match="TIMEOUT_S"):
        OpenAIEndpoint.from_env()


def test_a_retry_after_a_bad_reply_tells_the_model_what_was_wrong(server):
    server.replies = ['{"prompt": "x", "motion": {"turn_deg": 999}}',
                      '{"prompt": "The camera turns left 90 degrees.", "motion": {"turn_deg": 90, "forward": 0}}']
    OpenAIPrompter().build_prompt(_task(), "egomotion", _memory())
    first, second = (r["messages"] for r in server.requests)
    assert len(first) == 1 and len(second) == 3  # not the identical request again
    assert second[1] == {"role": "assistant", "content": '{"prompt": "x", "motion": {"turn_deg": 999}}'}
    assert "turn_deg" in second[2]["content"] and "could not be used" in second[2]["content"]


@pytest.mark.parametrize(("reply", "scores", "modes"), [
    ("<think>PA: 90 looks right, PP: 85 and VQ: 88, but wait", None, ["evaluator_missing"]),  # cut off: no answer
    ('{"PA": 8, "PP": 9, "VQ": 7}', None, ["evaluator_missing"]),  # a 0-10 scale, unsaid
    ('{"PA": "8/10", "PP": "9/10", "VQ": "7/10"}', (80.0, 90.0, 70.0), []),  # said: rescaled
    ('<answer>{"PA": 60, "PP": 70, "VQ": 90, "failure_modes": ["wrong-turn", "Route Stalled", "target_not_seen"]}</answer>',
     (60.0, 70.0, 90.0), ["wrong_turn", "route_stalled", "target_not_seen"]),
])
def test_judge_replies_never_give_invented_scores(reply, scores, modes):
    ev = parse_judge_reply(reply)
    assert (None if ev.scores is None else (ev.scores.PA, ev.scores.PP, ev.scores.VQ)) == scores
    assert ev.critique.failure_modes == modes


def test_every_failure_mode_an_evaluator_emits_parses():
    import re
    from pathlib import Path

    import stage1_agent.evaluators as evaluators
    from stage1_agent.replies import FAILURE_MODES

    emitted = set()
    for source in Path(evaluators.__file__).parent.glob("*.py"):
        emitted |= set(re.findall(r"modes\[\"([a-z_]+)\"\]", source.read_text()))
    assert {"route_stalled", "target_not_seen", "no_stop", "collision"} <= emitted
    assert emitted <= set(FAILURE_MODES), emitted - set(FAILURE_MODES)
