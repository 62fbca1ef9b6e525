"""Minimal client for any OpenAI-compatible chat-completions server (vLLM, Ollama, hosted).

Endpoint, model and key come from environment variables; the key is never logged or put in an
error message. Plain urllib keeps the dependency list unchanged.
"""

from __future__ import annotations

import base64
import json
import logging
import os
import urllib.error
import urllib.parse
import urllib.request
from dataclasses import dataclass, field
from typing import Any

import numpy as np

log = logging.getLogger(__name__)


class ModelReplyError(RuntimeError):
    """A model's reply stayed unusable after the bounded retries."""


_SECRET_QUERY_KEYS = ("key", "token", "secret", "password", "signature", "sig")


def redact_url(url: str) -> str:
    """`url` with any user:password and any key / token query value replaced by '***', for messages."""
    try:
        parts = urllib.parse.urlsplit(url)
    except ValueError:
        return "<unparsable URL>"
    netloc = parts.netloc
    if "@" in netloc:
        netloc = "***@" + netloc.rsplit("@", 1)[1]
    query = urllib.parse.urlencode(
        [(k, "***" if any(s in k.lower() for s in _SECRET_QUERY_KEYS) else v)
         for k, v in urllib.parse.parse_qsl(parts.query, keep_blank_values=True)], safe="*")
    return urllib.parse.urlunsplit((parts.scheme, netloc, parts.path, query, parts.fragment))


@dataclass(frozen=True)
class OpenAIEndpoint:
    base_url: str = field(repr=False)  # may carry credentials: messages show `shown_url`
    model: str
    api_key: str = field(default="", repr=False)
    timeout_s: float = 120.0

    @property
    def shown_url(self) -> str:
        return redact_url(self.base_url)

    @classmethod
    def from_env(cls, prefix: str = "ACTION_AGENT_OPENAI", model: str | None = None, timeout_s: float = 120.0) -> OpenAIEndpoint:
        """`{prefix}_BASE_URL`, `{prefix}_MODEL`, `{prefix}_API_KEY`, falling back to OPENAI_BASE_URL / OPENAI_API_KEY."""
        base = os.environ.get(f"{prefix}_BASE_URL") or os.environ.get("OPENAI_BASE_URL") or "http://127.0.0.1:8000/v1"
        name = model or os.environ.get(f"{prefix}_MODEL") or os.environ.get("OPENAI_MODEL") or ""
        if not name:
            raise ValueError(f"set {prefix}_MODEL (or pass model=) to use an OpenAI-compatible backend")
        key = os.environ.get(f"{prefix}_API_KEY") or os.environ.get("OPENAI_API_KEY") or ""
        return cls(base.rstrip("/"), name, key, timeout_s)


def image_part(image: np.ndarray, max_side: int = 512) -> dict[str, Any]:
    """An RGB uint8 image as a base64 JPEG data-URL content part."""
    import cv2

    h, w = image.shape[:2]
    s = min(1.0, max_side / max(h, w))
    if s < 1.0:
        image = cv2.resize(image, (int(w * s), int(h * s)), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", image[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 85])
    if not ok:
        raise ValueError("could not encode image")
    return {"type": "image_url", "image_url": {"url": "data:image/jpeg;base64," + base64.b64encode(buf.tobytes()).decode()}}


def chat(endpoint: OpenAIEndpoint, messages: list[dict[str, Any]], *, temperature: float = 0.0, max_tokens: int = 1024,
         seed: int | None = None) -> str:
    """One chat completion; returns the assistant text. Raises ModelReplyError on transport/format errors."""
    body: dict[str, Any] = {"model": endpoint.model, "messages": messages, "temperature": temperature, "max_tokens": max_tokens}
    if seed is not None:
        body["seed"] = seed
    req = urllib.request.Request(endpoint.base_url + "/chat/completions", data=json.dumps(body).encode(), method="POST",
                                 headers={"Content-Type": "application/json",
                                          **({"Authorization": f"Bearer {endpoint.api_key}"} if endpoint.api_key else {})})
    try:
        with urllib.request.urlopen(req, timeout=endpoint.timeout_s) as resp:
            data = json.loads(resp.read().decode("utf-8"))
    except urllib.error.HTTPError as err:
        raise ModelReplyError(f"{endpoint.shown_url} answered HTTP {err.code} for model {endpoint.model}") from None
    except (urllib.error.URLError, TimeoutError, json.JSONDecodeError) as err:
        raise ModelReplyError(f"{endpoint.shown_url} unreachable or bad JSON: {type(err).__name__}") from None
    try:
        return str(data["choices"][0]["message"]["content"] or "")
    except (KeyError, IndexError, TypeError):
        raise ModelReplyError("reply has no choices[0].message.content") from None
