"""A backend for any OpenAI-compatible chat-completions server (Ollama, vLLM, llama.cpp server, OpenAI).

``HttpBackend(base_url, model).chat(messages)`` POSTs to ``{base_url}/chat/completions`` (``base_url`` ends
in ``/v1`` for every server named above) and returns a ``Reply``. Plain JSON replies and Server-Sent-Event
streams (``stream=True``) are both understood.

Time: ``timeout_s`` is the budget of the whole ``chat()`` call, retries and back-off included, because the
caller is a control loop that has to act on time (it falls back to "stay" on ``BackendTimeout``). A stream
that keeps sending tokens slowly is cut at the deadline too, not only a silent one.

Failures: 5xx, 429 and connection failures (refused, reset, dropped mid-reply) are retried with exponential
back-off while ``retries`` and the budget allow; other 4xx are not (a bad key or request does not get
better). Every error message names the URL and, where there is one, the HTTP status.

The API key is read from the environment variable ``api_key_env`` at each call (so a key rotated while the
process runs is picked up) and goes only into the ``Authorization`` header: it is never logged, and it is
masked out of every error message, even where a server echoes it back in its error body.

``stop_after_agents = n``: the server knows nothing of our reply format, so the text is cut after the line
for agent n (``cut_after_agent``), and a stream is closed as soon as that line is complete, which saves the
tokens a small model would otherwise ramble on with.
"""

from __future__ import annotations

import functools
import json
import logging
import os
import re
import threading
import time
from typing import Any, Mapping, Optional, Sequence

import httpx

from ...core.errors import ConfigError
from .base import BackendError, BackendTimeout, Reply
from .options import check_base_url

log = logging.getLogger("llm_nar_ros.llm.http")

_SNIPPET_CHARS = 200     # how much of an error body goes into an exception message
CHECK_TIMEOUT_S = 5.0    # how long check() waits for the server's answer


# --------------------------------------------------------------------------------------------- agent cut

@functools.lru_cache(maxsize=64)
def _agent_line(n: int) -> re.Pattern:
    # "Agent 3:" at the start of a line, any case; small models also write "- Agent 3:" or "**Agent 3:**",
    # so a list bullet and bold markers are let through. "[ \t]" rather than "\s" keeps the match on one
    # line, and the ":" right after the number keeps "Agent 1" from matching "Agent 12:".
    return re.compile(rf"^[ \t]*(?:[-*+][ \t]+)?(?:\*\*)?agent[ \t]*{n}(?:\*\*)?[ \t]*:",
                      re.IGNORECASE | re.MULTILINE)


def _agent_line_end(text: str, n: int) -> Optional[tuple[int, bool]]:
    """Where the first line for agent ``n`` ends in ``text``, and whether a newline already closes it.

    ``None`` where there is no such line. The end excludes the line break (``\\n`` or ``\\r\\n``).
    """
    match = _agent_line(n).search(text)
    if match is None:
        return None
    newline = text.find("\n", match.end())
    if newline < 0:
        return len(text), False
    end = newline - 1 if newline > 0 and text[newline - 1] == "\r" else newline
    return end, True


def cut_after_agent(text: str, n: int) -> str:
    """``text`` up to the end of its first line that starts with ``Agent n:`` (any case); unchanged if none.

    Pure; the line break after the agent line is dropped with everything that follows it.
    """
    found = _agent_line_end(text, n)
    return text if found is None else text[:found[0]]


# --------------------------------------------------------------------------------------------- backend

class ServerUnreachable(BackendError):
    """``check()`` found no server at the URL (or the server refused the key): stop, do not fall back."""


class _Retryable(BackendError):
    """A failure worth another try (5xx, 429, a refused or dropped connection). Never leaves this module."""


class HttpBackend:
    """``LlmBackend`` over the OpenAI chat-completions protocol; see the module docstring."""

    name = "http"

    def __init__(self, base_url: str, model: str, api_key_env: str = "OPENAI_API_KEY", timeout_s: float = 30.0,
                 retries: int = 2, backoff_s: float = 0.5, temperature: float = 0.0, seed: Optional[int] = None,
                 stream: bool = False, extra_headers: Optional[Mapping[str, str]] = None,
                 client: Optional[httpx.Client] = None):
        base = check_base_url(base_url)
        if not model:
            raise ConfigError("HttpBackend: model is empty")
        if not timeout_s > 0:
            raise ConfigError(f"HttpBackend: timeout_s must be > 0, got {timeout_s!r}")
        if int(retries) != retries or retries < 0:
            raise ConfigError(f"HttpBackend: retries must be an integer >= 0, got {retries!r}")
        if not backoff_s >= 0:
            raise ConfigError(f"HttpBackend: backoff_s must be >= 0, got {backoff_s!r}")
        self.url = f"{base}/chat/completions"
        self.model = model
        self.api_key_env = api_key_env
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.backoff_s = float(backoff_s)
        self.temperature = float(temperature)
        self.seed = seed
        self.stream = bool(stream)
        self.extra_headers = dict(extra_headers or {})
        # A client handed in belongs to the caller (it may be shared); only our own one is closed by close().
        self._owns_client = client is None
        self._client = client if client is not None else httpx.Client(timeout=self.timeout_s)
        self._closed = False

    # ---------------------------------------------------------------------------------------- public

    def chat(self, messages: Sequence[dict], *, max_tokens: int = 256,
             stop_after_agents: Optional[int] = None) -> Reply:
        if self._closed:
            raise BackendError(f"HttpBackend for {self.url} is closed")
        if stop_after_agents is not None and (not isinstance(stop_after_agents, int) or stop_after_agents < 0):
            raise ConfigError(f"stop_after_agents must be an agent number >= 0, got {stop_after_agents!r}")
        start = time.monotonic()
        deadline = start + self.timeout_s
        key = os.environ.get(self.api_key_env, "") if self.api_key_env else ""
        headers = {"Accept": "text/event-stream" if self.stream else "application/json", **self.extra_headers}
        if key:
            headers["Authorization"] = f"Bearer {key}"
        body: dict[str, Any] = {"model": self.model, "messages": [dict(m) for m in messages],
                                "max_tokens": int(max_tokens), "temperature": self.temperature,
                                "stream": self.stream}
        if self.seed is not None:
            body["seed"] = int(self.seed)
        log.debug("POST %s model=%s messages=%d max_tokens=%d stream=%s key=%s", self.url, self.model,
                  len(body["messages"]), body["max_tokens"], self.stream, "set" if key else "none")

        retries = 0
        while True:
            try:
                result = self._attempt_with_deadline(body, headers, key, deadline, stop_after_agents)
                break
            except _Retryable as exc:
                message = str(exc)
                if retries >= self.retries:
                    raise BackendError(f"{message} (gave up after {retries} retries)") from None
                delay = self.backoff_s * (2 ** retries)
                if time.monotonic() + delay >= deadline:
                    raise BackendError(f"{message} (no time left in the {self.timeout_s:g} s budget to retry "
                                       f"after {retries} retries)") from None
                retries += 1
                log.warning("%s; retry %d/%d in %.2f s", message, retries, self.retries, delay)
                time.sleep(delay)

        text, meta = result.pop("text"), result.pop("meta")
        if stop_after_agents is not None:
            cut = cut_after_agent(text, stop_after_agents)
            meta["cut"] = cut != text
            text = cut
        meta.update(retries=retries, url=self.url, streamed=self.stream)
        return Reply(text=text, latency_s=time.monotonic() - start, meta=meta, **result)

    def check(self, timeout_s: float = CHECK_TIMEOUT_S) -> dict:
        """Ask the server once whether it is there: ``GET {base_url}/models`` (every server named in the module
        docstring has it). Any HTTP answer but a refused key counts as there (a server without the list
        still serves chats); nothing answering, or 401/403, raises ``ServerUnreachable`` naming the URL.
        Returns ``{"url", "status", "models"}`` (the model ids listed, where the reply lists any)."""
        url = self.url[:-len("/chat/completions")] + "/models"
        key = os.environ.get(self.api_key_env, "") if self.api_key_env else ""
        headers = {"Authorization": f"Bearer {key}"} if key else {}
        try:
            response = self._client.get(url, headers=headers, timeout=httpx.Timeout(float(timeout_s)))
        except httpx.HTTPError as exc:
            raise ServerUnreachable(f"GET {url}: nothing answers ({type(exc).__name__}: "
                                    f"{_redact(str(exc), key)})") from None
        if response.status_code in (401, 403):
            raise ServerUnreachable(f"GET {url}: HTTP {response.status_code}: the server refuses the key "
                                    f"(${self.api_key_env} {'is set' if key else 'is not set'})")
        models: list[str] = []
        try:
            data = response.json()
            models = [str(m.get("id")) for m in data.get("data", []) if isinstance(m, dict)]
        except (ValueError, AttributeError):
            pass   # not a model list: the server answered, which is what is asked here
        if models and self.model not in models:
            log.warning("%s lists %s but not the model %r", url, ", ".join(models[:8]), self.model)
        return {"url": url, "status": response.status_code, "models": models}

    def close(self) -> None:
        if not self._closed and self._owns_client:
            self._client.close()
        self._closed = True

    def __enter__(self) -> "HttpBackend":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---------------------------------------------------------------------------------------- one try

    def _attempt_with_deadline(self, body: dict, headers: dict, key: str, deadline: float,
                               stop_after_agents: Optional[int]) -> dict:
        # httpx timeouts are per socket operation, so a server that trickles one token every second never
        # trips them. The try runs in a helper thread and this thread waits only until the deadline; the
        # helper is told to stop and does so at its next chunk, or when its own read timeout (the budget
        # left at its start) fires, whichever comes first. The caller is never kept past the deadline.
        box: dict[str, Any] = {}
        cancel = threading.Event()

        def run() -> None:
            try:
                box["result"] = self._attempt(body, headers, deadline, cancel, stop_after_agents)
            except BackendError as exc:
                # A fresh exception of the same class with the key masked, made outside any "raise", so
                # it carries no __context__ that still holds the unmasked message.
                box["error"] = type(exc)(_redact(str(exc), key))
            except BaseException as exc:   # a bug: handed over to the calling thread as it is
                box["error"] = exc

        worker = threading.Thread(target=run, name="llm-http-request", daemon=True)
        worker.start()
        worker.join(max(0.0, deadline - time.monotonic()))
        if worker.is_alive():
            cancel.set()
            raise BackendTimeout(f"POST {self.url}: no complete reply within {self.timeout_s:g} s")
        if "error" in box:
            raise box["error"]
        return box["result"]

    def _attempt(self, body: dict, headers: dict, deadline: float, cancel: threading.Event,
                 stop_after_agents: Optional[int]) -> dict:
        left = deadline - time.monotonic()
        if left <= 0:
            raise BackendTimeout(f"POST {self.url}: no complete reply within {self.timeout_s:g} s")
        try:
            with self._client.stream("POST", self.url, json=body, headers=headers,
                                     timeout=httpx.Timeout(left)) as response:
                if not response.is_success:
                    response.read()
                    self._raise_for_status(response)
                # A server may answer a stream request with one JSON body (an error object, or because it
                # does not stream): read it as such rather than as an empty stream.
                is_json = response.headers.get("content-type", "").startswith("application/json")
                if self.stream and not is_json:
                    return self._read_stream(response, cancel, stop_after_agents)
                response.read()
                return self._parse_json(response.content)
        except httpx.TimeoutException as exc:
            raise BackendTimeout(f"POST {self.url}: no complete reply within {self.timeout_s:g} s "
                                 f"({type(exc).__name__})") from None
        except (httpx.ConnectError, httpx.ReadError, httpx.WriteError, httpx.RemoteProtocolError) as exc:
            # Refused, reset or dropped: a server that is restarting or loading a model comes back.
            raise _Retryable(f"POST {self.url}: connection failed ({type(exc).__name__}: {exc})") from None
        except httpx.HTTPError as exc:
            raise BackendError(f"POST {self.url}: {type(exc).__name__}: {exc}") from None

    def _raise_for_status(self, response: httpx.Response) -> None:
        status = response.status_code
        message = f"POST {self.url}: HTTP {status} {response.reason_phrase}: {_snippet(response.content)}"
        if status == 429 or status >= 500:
            raise _Retryable(message)
        raise BackendError(message)

    # ---------------------------------------------------------------------------------------- parsing

    def _parse_json(self, content: bytes) -> dict:
        try:
            data = json.loads(content)
        except ValueError:
            raise BackendError(f"POST {self.url}: the reply is not JSON: {_snippet(content)}") from None
        choice = self._first_choice(data)
        message = choice.get("message")
        if not isinstance(message, dict):
            raise BackendError(f"POST {self.url}: the reply has no 'choices[0].message'")
        text = message.get("content")
        if not isinstance(text, str):
            # None comes back where a model answered with tool calls only; we asked for text.
            raise BackendError(f"POST {self.url}: the reply has no 'choices[0].message.content'")
        return {"text": text, "model": str(data.get("model") or self.model), **_usage(data),
                "meta": {"finish_reason": choice.get("finish_reason"), "stopped_early": False}}

    def _first_choice(self, data: Any) -> dict:
        if isinstance(data, dict) and isinstance(data.get("error"), (dict, str)) and "choices" not in data:
            # Some servers answer 200 with an error object (a model that failed to load, for one).
            error = data["error"]
            detail = error.get("message", error) if isinstance(error, dict) else error
            raise BackendError(f"POST {self.url}: the server reported an error: {str(detail)[:_SNIPPET_CHARS]}")
        choices = data.get("choices") if isinstance(data, dict) else None
        if not isinstance(choices, list) or not choices or not isinstance(choices[0], dict):
            raise BackendError(f"POST {self.url}: the reply has no 'choices'")
        return choices[0]

    def _read_stream(self, response: httpx.Response, cancel: threading.Event,
                     stop_after_agents: Optional[int]) -> dict:
        text = ""
        model, usage, finish_reason = "", {}, None
        done = stopped_early = False
        for line in response.iter_lines():
            if cancel.is_set():
                break                          # the caller has already raised BackendTimeout
            line = line.strip()
            # Blank lines end an event; ":" lines are SSE comments (keep-alives); other fields we do not use.
            if not line.startswith("data:"):
                continue
            payload = line[len("data:"):].strip()
            if payload == "[DONE]":
                done = True
                break
            try:
                chunk = json.loads(payload)
            except ValueError:
                raise BackendError(f"POST {self.url}: a stream chunk is not JSON: {_snippet(payload)}") from None
            if not isinstance(chunk, dict):
                raise BackendError(f"POST {self.url}: a stream chunk is not a JSON object: {_snippet(payload)}")
            model = model or str(chunk.get("model") or "")
            if chunk.get("usage"):
                usage = _usage(chunk)          # usually in the last chunk, and only where the server sends it
            if not chunk.get("choices") and "error" not in chunk:
                continue                       # a usage-only chunk
            choice = self._first_choice(chunk)
            finish_reason = choice.get("finish_reason") or finish_reason
            delta = choice.get("delta")
            content = delta.get("content") if isinstance(delta, dict) else None
            if not isinstance(content, str) or not content:
                continue                       # the role-only first chunk, or the finish chunk
            text += content
            if stop_after_agents is not None:
                found = _agent_line_end(text, stop_after_agents)
                if found is not None and found[1]:
                    # The agent line is complete: leaving the "with" closes the connection mid-stream.
                    stopped_early = True
                    break
        if not (done or stopped_early or finish_reason or cancel.is_set()):
            # An EOF-delimited stream that stops early looks like a clean end; without [DONE] or a finish
            # reason the reply may be cut short, and a partial reply must not pass for a whole one.
            raise _Retryable(f"POST {self.url}: the stream ended before [DONE]")
        return {"text": text, "model": model or self.model, **usage,
                "meta": {"finish_reason": finish_reason, "stopped_early": stopped_early}}


# --------------------------------------------------------------------------------------------- helpers

def _usage(data: dict) -> dict:
    usage = data.get("usage")
    if not isinstance(usage, dict):
        return {}
    out = {}
    for name in ("prompt_tokens", "completion_tokens"):
        if isinstance(usage.get(name), int):
            out[name] = usage[name]
    return out


def _snippet(content: bytes | str) -> str:
    text = content.decode("utf-8", "replace") if isinstance(content, bytes) else content
    text = " ".join(text.split())
    return text if len(text) <= _SNIPPET_CHARS else text[:_SNIPPET_CHARS] + "..."


def _redact(message: str, key: str) -> str:
    # Servers may echo the key in an error body (which goes into our message); mask it wherever it is.
    return message.replace(key, "***") if key else message
