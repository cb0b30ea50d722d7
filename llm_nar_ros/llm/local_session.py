"""Local prompts for fleets: each agent asked about its own neighbourhood, every agent scored in one batch.

The paper's prompt holds the whole map and every agent; from 64 robots on random-32-32-10 (and on every
warehouse cell) it no longer fits SmolLM2's context (``bench/prompt_tokens.py``). Here each step gives every
agent its own short user turn (``prompts.local_step_prompt``: its position, goal and the window of the map
around it with the agents in it) after one shared system prompt (rules, no map), and the backend scores all
agents' five move words in one batched pass (``EmbeddedBackend.score_moves``: the shared prefix cached, one
branch per agent). There is no conversation to keep, so there are no resets: each step stands alone. A
backend failure makes every agent stay for that step (``fallback``), as in the paper's session.

Unsticking (``unstick=k``, off by default): an agent off its goal that has stood on one cell for the last
``k`` steps does not take its best word but draws from its own 5-way distribution (seeded per episode), with
that word, stay, and the moves its window shows closed (off the map, an obstacle) left out. Scored
decoding is deterministic, so a frozen state (two agents asking for one cell, both sent back; an agent
asking for an obstacle) would otherwise get the same answers for ever, and the tuned model is so sure of its
best word (often 0.99) that a plain draw repeats it too. The draw keeps the model's preference among the
rest. Each draw is counted (``SessionStats.sampled``).

``open_session(backend, grid, starts, goals, t_max, prompt=...)`` picks the session: ``paper``, ``local``,
or ``auto`` (local where a session of the paper's prompts from the start state would not fit the model's
context).
"""

from __future__ import annotations

import json
import time
import zlib
from pathlib import Path
from typing import IO, Optional, Sequence

import numpy as np

from ..core.errors import ConfigError
from ..core.grid import ACTION_DELTAS, ACTIONS, Cell, GridMap
from .backends.base import BackendError, LlmBackend
from .backends.scoring import MOVE_WORDS
from .parse import parse_reply
from .prompts import LOCAL_RADIUS, local_step_prompt, local_system_prompt, step_prompt, system_prompt
from .session import LlmSession, SessionStats, StepResult

PROMPTS = ("auto", "paper", "local", "local-next")
LOCAL_PROMPTS = ("local", "local-next")   # local-next: the local prompt with the four next cells in words


class LocalLlmSession:
    """One episode, each step scored per agent on local prompts; same ``step``/``stats``/``close`` as
    LlmSession."""

    def __init__(self, backend: LlmBackend, grid: GridMap, goals: Sequence[Cell], *, t_max: int,
                 radius: int = LOCAL_RADIUS, transcript: Optional[str | Path | IO[str]] = None, episode: str = "",
                 prompt: str = "local", unstick: int = 0, seed: int = 0):
        if not hasattr(backend, "score_moves"):
            raise BackendError(f"local prompts need a backend that scores moves (embedded); the "
                               f"{getattr(backend, 'name', 'given')} backend does not")
        if prompt not in LOCAL_PROMPTS:
            raise ConfigError(f"prompt: {prompt!r} is not a local prompt ({', '.join(LOCAL_PROMPTS)})")
        if isinstance(unstick, bool) or not isinstance(unstick, int) or unstick < 0:
            raise ConfigError(f"unstick: {unstick!r} is not a number of steps >= 0 (0: never sample)")
        self.unstick = unstick
        # one stream per episode: the same episode draws the same moves whatever ran before it
        self._rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(episode.encode())])
        self._still: list[int] = []          # per agent: steps in a row on the same cell, off its goal
        self._previous: list[Cell] = []
        self.backend, self.grid, self.radius, self.prompt = backend, grid, radius, prompt
        self.goals = [tuple(g) for g in goals]
        self.t_max = t_max
        self.system = {"role": "system", "content": local_system_prompt()}
        self.stats = SessionStats()
        self.episode = episode
        self._own_file = isinstance(transcript, (str, Path))
        self._transcript = open(transcript, "a", encoding="utf-8") if self._own_file else transcript

    def step(self, positions: Sequence[Cell], step: int) -> StepResult:
        positions = [tuple(map(int, p)) for p in positions]
        n = len(positions)
        convs = [[self.system, {"role": "user", "content": local_step_prompt(
            self.grid, positions, self.goals, i, step, self.t_max, self.radius, self.prompt == "local-next")}]
            for i in range(n)]
        answers = [f"Agent {i + 1}:" for i in range(n)]
        t0 = time.perf_counter()
        reply, error = None, ""
        stuck = self._stuck(positions)
        sampled: list[int] = []
        try:
            scores = self.backend.score_moves(convs, answers)
            sampled = sample_stuck(scores, stuck, self._rng, self.grid, positions)
            reply = scores.to_reply(answers, getattr(self.backend, "model_name", ""), prompt=self.prompt)
            parsed = parse_reply(reply.text, self.grid, positions)
        except BackendError as exc:
            error = str(exc)
            parsed = parse_reply("", self.grid, positions)
        latency = time.perf_counter() - t0
        self.stats.rounds += 1
        self.stats.latencies.append(latency)
        if reply is None:
            self.stats.fallbacks += 1
        else:
            self.stats.answers += n
            self.stats.invalid_answers += parsed.invalid
            self.stats.sampled += len(sampled)
        result = StepResult(actions=list(parsed.actions), parse=parsed, reply=reply, fallback=reply is None,
                            error=error, round_in_session=1, latency_s=latency)
        if self._transcript is not None:
            rec = {"episode": self.episode, "step": step, "prompt": self.prompt, "radius": self.radius,
                   "user": [c[1]["content"] for c in convs], "reply": reply.text if reply else None,
                   "error": error, "fallback": reply is None, "parse": parsed.as_dict(), "sampled": sampled,
                   "latency_s": round(latency, 4), "backend_meta": reply.meta if reply else {}}
            self._transcript.write(json.dumps(rec) + "\n")
            self._transcript.flush()
        return result

    def _stuck(self, positions: list[Cell]) -> list[bool]:
        """Which agents have stood, off their goals, on one cell for the last ``unstick`` steps."""
        if len(self._previous) != len(positions):
            self._still = [0] * len(positions)
        else:
            self._still = [s + 1 if p == q and p != g else 0
                           for s, p, q, g in zip(self._still, positions, self._previous, self.goals)]
        self._previous = list(positions)
        return [self.unstick > 0 and s >= self.unstick for s in self._still]

    def close(self) -> None:
        if self._own_file and self._transcript is not None:
            self._transcript.close()
            self._transcript = None


def sample_stuck(scores, stuck: Sequence[bool], rng: np.random.Generator, grid: GridMap,
                 positions: Sequence[Cell]) -> list[int]:
    """Each stuck agent's move drawn from its 5-way distribution without the word that kept it in place (its
    best word), without stay, and without a move off the map or into an obstacle (its window shows both), in
    proportion to the model's probabilities; ``scores.moves`` changed in place. An agent with no such move keeps
    its best word. Returns the agents drawn for, in order."""
    drawn = [i for i, s in enumerate(stuck) if s]
    if not drawn:
        return drawn
    probs = scores.probs.astype(np.float64)
    kept = []
    for i in drawn:
        (x, y), weights = positions[i], probs[i].copy()
        for w, word in enumerate(MOVE_WORDS):
            dx, dy = ACTION_DELTAS[ACTIONS.index(word)]
            if w == scores.moves[i] or word == "stay" or not grid.is_free((x + dx, y + dy)):
                weights[w] = 0.0
        if weights.sum() > 0:
            scores.moves[i] = int(rng.choice(len(weights), p=weights / weights.sum()))
            kept.append(i)
    return kept


def paper_session_messages(grid: GridMap, starts: Sequence[Cell], goals: Sequence[Cell], t_max: int,
                           rounds_per_session: int = 5) -> list[dict]:
    """The longest conversation a session of the paper's prompts reaches before its reset: the system prompt
    (rules and map) and ``rounds_per_session`` rounds of step prompt (on the start state) and a
    one-line-per-agent reply. ``bench/prompt_tokens.py`` reports its size per cell."""
    messages = [{"role": "system", "content": system_prompt(grid)}]
    user = {"role": "user", "content": step_prompt(starts, goals, 0, t_max)}
    reply = {"role": "assistant", "content": "\n".join(f"Agent {i + 1}: stay" for i in range(len(goals)))}
    return messages + [user, reply] * rounds_per_session


def paper_prompt_fits(backend: LlmBackend, grid: GridMap, starts: Sequence[Cell], goals: Sequence[Cell],
                      t_max: int, rounds_per_session: int = 5) -> bool:
    """Whether ``paper_session_messages`` fits the backend's context (True where the backend cannot tell: a
    server's context is unknown here)."""
    count, ctx = getattr(backend, "count_prompt_tokens", None), getattr(backend, "context_tokens", None)
    if count is None or not ctx:
        return True
    return count(paper_session_messages(grid, starts, goals, t_max, rounds_per_session)) <= ctx


def open_session(backend: LlmBackend, grid: GridMap, starts: Sequence[Cell], goals: Sequence[Cell], t_max: int, *,
                 prompt: str = "auto", rounds_per_session: int = 5, invalid_rounds: int = 3, transcript=None,
                 episode: str = "", unstick: int = 0, seed: int = 0):
    """The LLM session of one episode (``starts``: the state it begins from): the paper's (LlmSession) or the
    local one (LocalLlmSession)."""
    if prompt not in PROMPTS:
        raise ConfigError(f"unknown prompt {prompt!r} (known: {', '.join(PROMPTS)})")
    if prompt == "auto":
        fits = paper_prompt_fits(backend, grid, starts, goals, t_max, rounds_per_session)
        prompt = "paper" if fits or not hasattr(backend, "score_moves") else "local"
    if prompt in LOCAL_PROMPTS:
        return LocalLlmSession(backend, grid, goals, t_max=t_max, transcript=transcript, episode=episode,
                               prompt=prompt, unstick=unstick, seed=seed)
    if unstick:
        raise ConfigError(f"unstick: {unstick} needs a local prompt ({', '.join(LOCAL_PROMPTS)}): the paper's "
                          "session is not scored per agent")
    return LlmSession(backend, grid, goals, t_max=t_max, rounds_per_session=rounds_per_session,
                      invalid_rounds=invalid_rounds, transcript=transcript, episode=episode)
