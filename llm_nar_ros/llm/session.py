"""One episode's conversation with the LLM, with the paper's reset mechanism and a transcript.

Each step the session sends the system prompt (role, rules, the episode's map), the rounds since the last
reset (bounded), and the step prompt of the current state; parses the reply into one action per agent.
Reset (the paper's mechanism, "clear its head"): after ``rounds_per_session`` (m = 5) rounds, or after
``invalid_rounds`` (3) consecutive rounds in which no agent's answer was usable, the conversation restarts
from the current positions as a new start. A backend failure or timeout makes every agent stay for that
step (``fallback``) and is counted; it never raises to the caller.

The transcript (optional) is JSON lines, one per round: episode, step, the messages sent, the reply, the
parse result, reset and fallback flags, latency.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Optional, Sequence

from ..core.errors import ConfigError
from ..core.grid import Cell, GridMap
from .backends.base import BackendError, LlmBackend, Reply
from .parse import ParseResult, parse_reply
from .prompts import step_prompt, system_prompt


@dataclass
class StepResult:
    actions: list[int]
    parse: ParseResult
    reply: Optional[Reply]          # None when the backend failed
    fallback: bool                  # the backend failed: everyone stays
    error: str = ""
    reset_before: bool = False      # the conversation was restarted before this round
    round_in_session: int = 0       # 1 for the first round after a (re)start
    latency_s: float = 0.0


@dataclass
class SessionStats:
    rounds: int = 0
    resets: int = 0
    fallbacks: int = 0
    invalid_answers: int = 0        # agent answers that became stay
    answers: int = 0
    duplicates: int = 0
    extra: int = 0
    sampled: int = 0                # stuck agents whose move was drawn from their distribution (local prompts)
    latencies: list[float] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"rounds": self.rounds, "resets": self.resets, "fallbacks": self.fallbacks,
                "invalid_answers": self.invalid_answers, "answers": self.answers,
                "invalid_rate": self.invalid_answers / self.answers if self.answers else 0.0,
                "duplicates": self.duplicates, "extra": self.extra, "sampled": self.sampled}


class LlmSession:
    def __init__(self, backend: LlmBackend, grid: GridMap, goals: Sequence[Cell], *, t_max: int,
                 rounds_per_session: int = 5, invalid_rounds: int = 3, max_tokens: Optional[int] = None,
                 transcript: Optional[str | Path | IO[str]] = None, episode: str = ""):
        if rounds_per_session < 1 or invalid_rounds < 1:
            raise ConfigError(f"rounds_per_session and invalid_rounds must be >= 1, got {rounds_per_session} and "
                              f"{invalid_rounds}")
        self.backend, self.grid = backend, grid
        self.goals = [tuple(g) for g in goals]
        self.t_max, self.m, self.k = t_max, rounds_per_session, invalid_rounds
        # "Agent 16: right" is about 6 tokens; small models add bullets and words, so leave twice that
        # (the backends stop after the last agent's line anyway).
        self.max_tokens = max_tokens or 16 + 12 * len(self.goals)
        self.system = {"role": "system", "content": system_prompt(grid)}
        self.history: list[dict] = []   # user/assistant messages since the last (re)start
        self.round = 0                  # rounds since the last (re)start
        self.bad_streak = 0             # consecutive rounds with no usable answer
        self.pending_reset = False
        self.stats = SessionStats()
        self.episode = episode
        self._own_file = isinstance(transcript, (str, Path))
        self._transcript = open(transcript, "a", encoding="utf-8") if self._own_file else transcript

    def _restart(self) -> None:
        self.history, self.round, self.bad_streak = [], 0, 0
        self.stats.resets += 1

    def step(self, positions: Sequence[Cell], step: int) -> StepResult:
        positions = [tuple(map(int, p)) for p in positions]
        reset_before = False
        if self.pending_reset or self.round >= self.m:
            self._restart()
            reset_before, self.pending_reset = True, False
        user = {"role": "user", "content": step_prompt(positions, self.goals, step, self.t_max)}
        messages = [self.system, *self.history, user]
        t0 = time.perf_counter()
        reply, error = None, ""
        try:
            reply = self.backend.chat(messages, max_tokens=self.max_tokens, stop_after_agents=len(positions))
            parsed = parse_reply(reply.text, self.grid, positions)
        except BackendError as exc:
            error = str(exc)
            parsed = parse_reply("", self.grid, positions)
        latency = time.perf_counter() - t0
        self.round += 1
        self.stats.rounds += 1
        self.stats.latencies.append(latency)
        if reply is None:
            # The failed round counts towards m and the invalid streak; no turn is kept (a user turn
            # without its answer would confuse the next call).
            self.stats.fallbacks += 1
        else:
            self.history += [user, {"role": "assistant", "content": reply.text}]
            self.stats.answers += len(positions)
            self.stats.invalid_answers += parsed.invalid
            self.stats.duplicates += parsed.duplicates
            self.stats.extra += parsed.extra
        if reply is None or parsed.invalid == len(positions):
            self.bad_streak += 1
            if self.bad_streak >= self.k:
                self.pending_reset = True
        else:
            self.bad_streak = 0
        result = StepResult(actions=list(parsed.actions), parse=parsed, reply=reply, fallback=reply is None,
                            error=error, reset_before=reset_before, round_in_session=self.round,
                            latency_s=latency)
        self._log(step, messages, result)
        return result

    def _log(self, step: int, messages: list[dict], r: StepResult) -> None:
        if self._transcript is None:
            return
        rec = {"episode": self.episode, "step": step, "round": r.round_in_session, "reset_before": r.reset_before,
               "messages": messages, "reply": r.reply.text if r.reply else None, "error": r.error,
               "fallback": r.fallback, "parse": r.parse.as_dict(), "latency_s": round(r.latency_s, 4),
               "backend_meta": r.reply.meta if r.reply else {}}
        self._transcript.write(json.dumps(rec) + "\n")
        self._transcript.flush()

    def close(self) -> None:
        if self._own_file and self._transcript is not None:
            self._transcript.close()
            self._transcript = None
