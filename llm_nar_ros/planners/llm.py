"""The LLM alone as a planner: one session per episode, the reply parsed, the environment's rules applied.

``unstick``/``seed``: local prompts only (``llm.local_session``): a stuck agent's move drawn from its own
distribution, one seeded stream per episode (its ``source``).

After ``act``: ``last`` holds the session's StepResult (reply, parse, fallback, reset); ``stats()`` gives the
episode's counts (rounds, resets, invalid answers and rate, fallbacks) as a dict.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence

from ..core.env import resolve_joint_action
from ..core.grid import Cell
from ..core.instance import MAPFInstance
from ..llm.backends.base import LlmBackend
from ..llm.local_session import LocalLlmSession, open_session
from ..llm.session import LlmSession, StepResult


class LlmPlanner:
    name = "llm"

    def __init__(self, backend: LlmBackend, *, rounds_per_session: int = 5, invalid_rounds: int = 3,
                 transcript_dir: Optional[str | Path] = None, prompt: str = "auto", unstick: int = 0,
                 seed: int = 0):
        self.backend, self.prompt, self.unstick, self.seed = backend, prompt, unstick, seed
        self.m, self.k = rounds_per_session, invalid_rounds
        self.transcript_dir = Path(transcript_dir) if transcript_dir else None
        self.session: Optional[LlmSession | LocalLlmSession] = None
        self.instance: Optional[MAPFInstance] = None
        self.last: Optional[StepResult] = None
        self.episodes = 0

    def reset(self, instance: MAPFInstance) -> None:
        if self.session is not None:
            self.session.close()
        self.instance = instance
        self.episodes += 1
        transcript = None
        if self.transcript_dir is not None:
            self.transcript_dir.mkdir(parents=True, exist_ok=True)
            name = (instance.source or "episode").replace("/", "_")
            transcript = self.transcript_dir / f"{name}-{self.episodes:04d}.jsonl"
        self.session = open_session(self.backend, instance.grid, instance.starts, instance.goals, instance.t_max,
                                    prompt=self.prompt, rounds_per_session=self.m, invalid_rounds=self.k,
                                    transcript=transcript, episode=instance.source, unstick=self.unstick,
                                    seed=self.seed)

    def stats(self) -> dict:
        """The current episode's counts, JSON-ready (under the key ``llm`` in evaluation records)."""
        return {"llm": self.session.stats.as_dict() if self.session else {}}

    @property
    def last_inference_s(self) -> float:
        return self.last.latency_s if self.last else 0.0

    def act(self, positions: Sequence[Cell], step: int) -> list[int]:
        if self.session is None or self.instance is None:
            raise RuntimeError("act() before reset()")
        self.last = self.session.step(positions, step)
        _, executed, _, _ = resolve_joint_action(self.instance.grid, positions, self.last.actions)
        return executed

    def close(self) -> None:
        if self.session is not None:
            self.session.close()
        self.backend.close()
