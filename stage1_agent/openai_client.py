"""Minimal client for any OpenAI-compatible chat-completions server (vLLM, Ollama, hosted).

Endpoint, model and key come from environment variables; the key is never logged or put in an
error message. Plain urllib keeps the dependency list unchanged.
"""

from __future__ import annotations

import base64
import http.client
import json
import logging
import os
import time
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
    retries: int = 4  # extra tries after a rate limit (429), a server error (5xx) or a transport failure
    backoff_s: float = 1.0  # first wait; doubled per try, unless the server's Retry-After says otherwise

    @property
    def shown_url(self) -> str:
        return redact_url(self.base_url)

    @classmethod
    def from_env(cls, prefix: str = "ACTION_AGENT_OPENAI", model: str | None = None, timeout_s: float | None = None,
                 retries: int | None = None) -> OpenAIEndpoint:
        """`{prefix}_BASE_URL`, `{prefix}_MODEL`, `{prefix}_API_KEY`, `{prefix}_TIMEOUT_S`, `{prefix}_RETRIES`,
        falling back to OPENAI_BASE_URL / OPENAI_API_KEY; arguments win over the environment."""
        base = os.environ.get(f"{prefix}_BASE_URL") or os.environ.get("OPENAI_BASE_URL") or "http://127.0.0.1:8000/v1"
        name = model or os.environ.get(f"{prefix}_MODEL") or os.environ.get("OPENAI_MODEL") or ""
        if not name:
            raise ValueError(f"set {prefix}_MODEL (or pass model=) to use an OpenAI-compatible backend")
        key = os.environ.get(f"{prefix}_API_KEY") or os.environ.get("OPENAI_API_KEY") or ""
        try:
            timeout = float(timeout_s if timeout_s is not None else os.environ.get(f"{prefix}_TIMEOUT_S", 120.0))
            tries = int(retries if retries is not None else os.environ.get(f"{prefix}_RETRIES", 4))
        except ValueError:
            raise ValueError(f"{prefix}_TIMEOUT_S must be seconds and {prefix}_RETRIES a whole number") from None
        if timeout <= 0 or tries < 0:
            raise ValueError(f"{prefix}_TIMEOUT_S must be > 0 and {prefix}_RETRIES >= 0")
        return cls(base.rstrip("/"), name, key, timeout, tries)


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


RETRY_STATUS = (408, 409, 429, 500, 502, 503, 504)
MAX_WAIT_S = 60.0
_sleep = time.sleep  # tests replace it


def _retry_after(err: urllib.error.HTTPError) -> float | None:
    """The server's Retry-After in seconds (the delta form), if it sent one."""
    value = err.headers.get("Retry-After") if err.headers is not None else None
    try:
        return max(0.0, float(value)) if value is not None else None
    except ValueError:
        return None


def chat(endpoint: OpenAIEndpoint, messages: list[dict[str, Any]], *, temperature: float = 0.0, max_tokens: int = 1024,
         seed: int | None = None) -> str:
    """One chat completion; returns the assistant text.

    Rate limits, server errors and transport failures (refused or reset connections, timeouts, bodies cut
    short) are retried `endpoint.retries` times with exponential backoff that honours Retry-After; other HTTP
    errors and malformed replies raise `ModelReplyError` at once, with a message that names no secret."""
    body: dict[str, Any] = {"model": endpoint.model, "messages": messages, "temperature": temperature, "max_tokens": max_tokens}
    if seed is not None:
        body["seed"] = seed
    payload = json.dumps(body).encode()
    headers = {"Content-Type": "application/json", **({"Authorization": f"Bearer {endpoint.api_key}"} if endpoint.api_key else {})}
    where = f"{endpoint.shown_url} (model {endpoint.model})"
    for attempt in range(endpoint.retries + 1):
        wait = min(MAX_WAIT_S, endpoint.backoff_s * 2 ** attempt)
        req = urllib.request.Request(endpoint.base_url + "/chat/completions", data=payload, method="POST", headers=headers)
        try:
            with urllib.request.urlopen(req, timeout=endpoint.timeout_s) as resp:
                raw = resp.read()
            break
        except urllib.error.HTTPError as err:
            if err.code not in RETRY_STATUS:
                raise ModelReplyError(f"{where} answered HTTP {err.code}") from None
            why = f"HTTP {err.code}"
            wait = min(MAX_WAIT_S, _retry_after(err) if _retry_after(err) is not None else wait)
        except (urllib.error.URLError, TimeoutError, ConnectionError, http.client.HTTPException) as err:
            why = type(err).__name__
        if attempt == endpoint.retries:
            raise ModelReplyError(f"{where} failed after {attempt + 1} tries (last: {why}); check the server "
                                  f"or raise the timeout ({endpoint.timeout_s:.0f} s) and retries") from None
        log.warning("%s: %s; retry %d/%d in %.1f s", where, why, attempt + 1, endpoint.retries, wait)
        _sleep(wait)
    try:
        data = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ModelReplyError(f"{where} sent a reply body that is not UTF-8 text") from None
    except json.JSONDecodeError:
        raise ModelReplyError(f"{where} sent a reply body that is not JSON") from None
    try:
        return str(data["choices"][0]["message"]["content"] or "")
    except (KeyError, IndexError, TypeError):
        raise ModelReplyError(f"{where}: the reply has no choices[0].message.content") from None


def correction(reply: str, problem: str) -> list[dict[str, Any]]:
    """Messages that show the model its unusable reply and say what was wrong with it, for the next try."""
    return [{"role": "assistant", "content": reply[:4000]},
            {"role": "user", "content": f"That reply could not be used: {problem}. Answer again with only the JSON object asked for."}]
