"""The one client for OpenAI-compatible servers (``vllm serve``, any ``/v1`` endpoint): chat completions with one
retry policy. The CoT teacher (``data.cot.openai_teacher``) and the policy's ``openai`` backend (``policy.generate``)
both post through it.

Retry policy: timeouts, connection errors, HTTP 408 / 409 / 425 / 429 and every 5xx are retried up to
``max_retries`` times, waiting ``backoff_s * 2 ** (k - 1)`` seconds before retry ``k`` (capped at 60 s); any other
status, and a 200 whose body is not a chat completion, fails at once (it would not change on retry).

The API key is sent as a bearer token; it is never part of ``repr``, an error message or a result.

Example:
    >>> c = ChatClient("http://127.0.0.1:1/v1", api_key="sk-secret", timeout_s=1.0, max_retries=0, backoff_s=0.0)
    >>> "sk-secret" in repr(c)
    False
    >>> try:
    ...     c.chat({"model": "m", "messages": []})
    ... except ChatError as e:
    ...     e.reason.startswith("connection:"), e.requests
    (True, 0)
    >>> c.close()
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import httpx

RETRY_STATUS = frozenset({408, 409, 425, 429})  # plus every 5xx
MAX_BACKOFF_S = 60.0


@dataclass(frozen=True)
class ChatResult:
    """A completion: its text (None if the server sent ``content: null``), token usage and accounting.

    ``latency_s`` is the round trip of the request that succeeded; ``requests`` counts the responses received
    (including retried ones), ``retries`` the retries, ``latency_total_s`` the round trips of all responses.
    """

    text: str | None
    prompt_tokens: int
    completion_tokens: int
    latency_s: float
    requests: int
    retries: int
    latency_total_s: float


class ChatError(RuntimeError):
    """No completion: ``reason`` is ``timeout``, ``connection:<error>``, ``http_<status>`` or ``bad_response``."""

    def __init__(self, reason: str, detail: str, requests: int, retries: int, latency_total_s: float) -> None:
        shown = reason.replace("http_", "HTTP ")  # "HTTP 400: <body>" for people, ``reason`` for code
        super().__init__(f"{shown}: {detail}" if detail else shown)
        self.reason, self.requests, self.retries, self.latency_total_s = reason, requests, retries, latency_total_s


class ChatClient:
    """``POST {base_url}/chat/completions``, thread-safe (one connection pool of ``concurrency`` connections)."""

    def __init__(
        self,
        base_url: str,
        api_key: str = "",
        timeout_s: float = 60.0,
        max_retries: int = 2,
        backoff_s: float = 0.5,
        concurrency: int = 8,
    ) -> None:
        if max_retries < 0 or backoff_s < 0 or timeout_s <= 0 or concurrency < 1:
            raise ValueError("max_retries >= 0, backoff_s >= 0, timeout_s > 0 and concurrency >= 1 are required")
        self.base_url, self.max_retries, self.backoff_s = base_url, max_retries, backoff_s
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self._client = httpx.Client(
            base_url=base_url, headers=headers, timeout=timeout_s, limits=httpx.Limits(max_connections=concurrency)
        )

    def __repr__(self) -> str:
        return f"ChatClient(base_url={self.base_url!r}, max_retries={self.max_retries})"

    def chat(self, body: dict[str, Any]) -> ChatResult:
        """The completion of one request body (``model``, ``messages``, sampling fields); raises :class:`ChatError`."""
        requests, latency_total, reason, detail = 0, 0.0, "unknown", ""
        for retry in range(self.max_retries + 1):
            if retry:
                time.sleep(min(self.backoff_s * 2 ** (retry - 1), MAX_BACKOFF_S))
            t0 = time.perf_counter()
            try:
                resp = self._client.post("/chat/completions", json=body)
            except httpx.TimeoutException:
                reason, detail = "timeout", ""
                continue
            except httpx.TransportError as e:
                reason, detail = f"connection:{type(e).__name__}", str(e)
                continue
            latency = time.perf_counter() - t0
            requests, latency_total = requests + 1, latency_total + latency
            if resp.status_code in RETRY_STATUS or resp.status_code >= 500:
                reason, detail = f"http_{resp.status_code}", resp.text[:200]
                continue
            if resp.status_code != 200:
                raise ChatError(f"http_{resp.status_code}", resp.text[:200], requests, retry, latency_total)
            try:
                payload = resp.json()
                text = payload["choices"][0]["message"].get("content")
                usage = payload.get("usage") or {}
                prompt_tokens, completion_tokens = (
                    int(usage.get("prompt_tokens", 0)),
                    int(usage.get("completion_tokens", 0)),
                )
            except (ValueError, KeyError, IndexError, TypeError, AttributeError):
                raise ChatError("bad_response", resp.text[:200], requests, retry, latency_total) from None
            if text is not None and not isinstance(text, str):
                raise ChatError("bad_response", "content is not text", requests, retry, latency_total)
            return ChatResult(text, prompt_tokens, completion_tokens, latency, requests, retry, latency_total)
        raise ChatError(reason, detail, requests, self.max_retries, latency_total)

    def close(self) -> None:
        self._client.close()

    def __enter__(self) -> ChatClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
