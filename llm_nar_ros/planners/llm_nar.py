"""LLM-NAR as a planner: the LLM's Theta and the GNN-NAR's X_L of the same state, fused, then acting.

Each step: the LLM session answers the state (Theta from its parsed reply and, for ``hidden``/``both``
kinds, its hidden states); the frozen GNN-NAR gives X_L, its own logits and the communication graph; the
fusion network turns Theta and X_L into action logits; the acting mode (shielded by default, the same as
the NAR planner's) turns those into a joint action that obeys the environment's rules. When the LLM fails
or times out for a step (the session's fallback), that step acts on the NAR's logits alone and it is counted
(``nar_only_steps``).

``fused_logits`` is the pure step the ``fusion`` node shares.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
import torch

from ..core.env import resolve_joint_action
from ..core.errors import ConfigError
from ..core.grid import Cell
from ..core.instance import MAPFInstance
from ..core.observation import agent_graph
from ..fusion.checkpoint import DEFAULT_CHECKPOINT, check_fits_nar, load_fusion
from ..fusion.model import FusionNet
from ..llm.backends.base import LlmBackend
from ..llm.local_session import LocalLlmSession, open_session
from ..llm.session import LlmSession
from ..llm.theta import theta as theta_of
from ..llm.theta import needs_hidden, theta_width
from ..nar.acting import choose_actions
from ..nar.checkpoint import DEFAULT_CHECKPOINT as NAR_CHECKPOINT
from .nar import NarPlanner


def fused_logits(model: FusionNet, theta: np.ndarray, x_l: np.ndarray, adjacency: Optional[np.ndarray]) -> np.ndarray:
    """Action logits (N, 5) from Theta (N, W), X_L (N, D) and the agent graph (N, N, nonzero = linked)."""
    n = theta.shape[0]
    if x_l.shape[0] != n:
        raise ValueError(f"Theta has {n} agents, X_L {x_l.shape[0]}")
    cross = None
    if adjacency is not None:
        cross = torch.from_numpy((np.asarray(adjacency) != 0) | np.eye(n, dtype=bool))[None]
    with torch.inference_mode():
        out = model(torch.from_numpy(np.asarray(theta, np.float32))[None],
                    torch.from_numpy(np.asarray(x_l, np.float32))[None], cross_mask=cross)
    return out[0].numpy()


class LlmNarPlanner:
    """After ``act``: ``last_llm`` (the session's StepResult), ``last_logits`` (fused, or the NAR's on a
    fallback step), ``last_nar_only`` and ``last_inference_s``."""

    name = "llm_nar"

    def __init__(self, backend: LlmBackend, fusion_checkpoint: str | Path = DEFAULT_CHECKPOINT,
                 nar_checkpoint: str | Path = NAR_CHECKPOINT, *, acting: str = "shielded", seed: int = 0,
                 threads: int = 1, close_gates: bool = False, fusion_model: Optional[FusionNet] = None,
                 nar_model=None, rounds_per_session: int = 5, invalid_rounds: int = 3,
                 transcript_dir: Optional[str | Path] = None, spare_parked: bool = True, escape: bool = True,
                 prompt: str = "auto"):
        self.backend, self.prompt = backend, prompt
        self.nar = NarPlanner(nar_checkpoint, acting=acting, seed=seed, threads=threads, model=nar_model,
                              spare_parked=spare_parked, escape=escape)
        if fusion_model is None:
            fusion_model, self.fusion_meta = load_fusion(fusion_checkpoint)
        else:
            self.fusion_meta = {}
        check_fits_nar(fusion_model, self.nar.model.cfg.feature_dim, str(fusion_checkpoint))
        self.fusion = fusion_model.eval()
        if close_gates:
            self.fusion.close_gates()
        self.kind = self.fusion.cfg.theta_kind
        self.hidden_width = 0
        if needs_hidden(self.kind):
            self.hidden_width = int(getattr(backend, "width", 0) or 0)
            if not self.hidden_width or not hasattr(backend, "hidden_states"):
                raise ConfigError(f"the fusion expects Theta {self.kind!r}, which needs the LLM's hidden states; "
                                  f"the {getattr(backend, 'name', 'given')} backend does not expose them")
            backend.hidden_states = True
        width = theta_width(self.kind, self.hidden_width)
        if width != self.fusion.cfg.theta_dim:
            raise ConfigError(f"the fusion expects Theta {self.fusion.cfg.theta_dim} wide, the LLM gives {width} "
                              f"({self.kind}); was it trained with another model?")
        self.acting = acting
        self.decider = FusionDecider(self.fusion, self.nar, "llm_nar")   # the one fuse-and-act path
        self.m, self.k = rounds_per_session, invalid_rounds
        self.transcript_dir = Path(transcript_dir) if transcript_dir else None
        self.session: Optional[LlmSession | LocalLlmSession] = None
        self.instance: Optional[MAPFInstance] = None
        self.episodes = 0
        self.last_llm = None
        self.last_logits: Optional[np.ndarray] = None
        self.last_nar_only = False
        self.last_inference_s = 0.0
        self.nar_only_steps = 0
        self.agree_llm = self.agree_nar = self.decisions = 0

    @property
    def seed(self) -> int:
        return self.nar.seed

    @seed.setter
    def seed(self, value: int) -> None:
        self.nar.seed = value

    def reset(self, instance: MAPFInstance) -> None:
        if self.session is not None:
            self.session.close()
        self.instance = instance
        self.episodes += 1
        self.decider.reset(instance)
        transcript = None
        if self.transcript_dir is not None:
            self.transcript_dir.mkdir(parents=True, exist_ok=True)
            name = (instance.source or "episode").replace("/", "_")
            transcript = self.transcript_dir / f"{name}-{self.episodes:04d}.jsonl"
        self.session = open_session(self.backend, instance.grid, instance.starts, instance.goals, instance.t_max,
                                    prompt=self.prompt, rounds_per_session=self.m, invalid_rounds=self.k,
                                    transcript=transcript, episode=instance.source)
        self.nar_only_steps = self.agree_llm = self.agree_nar = self.decisions = 0

    def stats(self) -> dict:
        return {"llm": self.session.stats.as_dict() if self.session else {},
                "fusion": {"nar_only_steps": self.nar_only_steps, "decisions": self.decisions,
                           "agree_llm": self.agree_llm, "agree_nar": self.agree_nar}}

    def close(self) -> None:
        if self.session is not None:
            self.session.close()
        self.backend.close()

    def act(self, positions: Sequence[Cell], step: int) -> list[int]:
        if self.session is None or self.instance is None:
            raise RuntimeError("act() before reset()")
        positions = [tuple(map(int, p)) for p in positions]
        t0 = time.perf_counter()
        nar_logits, x_l = self.nar.infer(positions)   # validates the positions
        r = self.session.step(positions, step)
        self.last_llm = r
        if r.fallback:
            logits, self.last_nar_only = nar_logits, True
            self.nar_only_steps += 1
        else:
            th = theta_of(self.kind, r.parse, r.reply, self.hidden_width)
            logits = self.decider.fuse(positions, th, x_l, self.nar.last_adjacency)
            self.last_nar_only = False
            best = logits.argmax(-1)
            self.decisions += len(best)
            self.agree_llm += int(sum(int(b) == a for b, a, ok in zip(best, r.parse.actions, r.parse.valid) if ok))
            self.agree_nar += int((best == nar_logits.argmax(-1)).sum())
        executed = self.decider.act_on(positions, logits)
        self.last_logits = logits
        self.last_inference_s = time.perf_counter() - t0
        return executed


FUSION_MODES = ("llm_nar", "nar", "llm")


class FusionDecider:
    """The fusion node's core: one joint action per (episode, step) from whichever inputs arrived.

    ``mode`` ``llm_nar`` fuses Theta with X_L (falling back to the NAR alone without Theta, to the LLM alone
    without X_L); ``nar`` acts on the NAR's logits (its MLP head over X_L); ``llm`` on the LLM's parsed
    actions. Acting (shielded by default) and the environment's rules make the answer executable. ``decide``
    returns ``(executed actions, source)`` with source one of ``llm_nar``, ``nar``, ``llm``; a Theta or X_L with
    NaN or inf values counts as missing.
    """

    def __init__(self, fusion: FusionNet, nar: NarPlanner, mode: str = "llm_nar"):
        if mode not in FUSION_MODES:
            raise ConfigError(f"mode: unknown {mode!r} (known: {', '.join(FUSION_MODES)})")
        check_fits_nar(fusion, nar.model.cfg.feature_dim)
        self.fusion, self.nar, self.mode = fusion.eval(), nar, mode
        self.instance: Optional[MAPFInstance] = None

    def reset(self, instance: MAPFInstance) -> None:
        self.instance = instance
        self.nar.reset(instance)

    def fuse(self, positions: Sequence[Cell], theta: np.ndarray, x_l: np.ndarray,
             adjacency: Optional[np.ndarray] = None) -> np.ndarray:
        """Fused logits (N, 5); the agent graph is computed from the positions unless given."""
        if adjacency is None:
            adjacency = agent_graph(positions, self.nar.spec.comm_radius)
        return fused_logits(self.fusion, theta, x_l, adjacency)

    def act_on(self, positions: Sequence[Cell], logits: np.ndarray) -> list[int]:
        """The executed joint action for these logits (the NAR's acting mode, then the environment's rules)."""
        _, executed = choose_actions(self.nar.acting, self.instance.grid, positions, logits, self.nar.rng, 1.0,
                                     self.nar.shield)
        return executed

    def decide(self, positions: Sequence[Cell], theta: Optional[np.ndarray] = None,
               x_l: Optional[np.ndarray] = None, llm_actions: Optional[Sequence[int]] = None) -> tuple[list[int], str]:
        if self.instance is None:
            raise RuntimeError("decide() before reset()")
        positions = [tuple(map(int, p)) for p in positions]
        n = len(positions)
        for name, arr in (("theta", theta), ("x_l", x_l), ("llm_actions", llm_actions)):
            if arr is not None and len(arr) != n:
                raise ValueError(f"{name} has {len(arr)} agents, the state {n}")
        # NaN or inf in Theta or X_L would reach every agent's logits through the attention: all "stay" under
        # greedy or shielded acting, a crash under sample. Such an input is set aside, as if it had not come.
        unusable = [name for name, arr in (("Theta", theta), ("X_L", x_l))
                    if arr is not None and not np.isfinite(np.asarray(arr, np.float32)).all()]
        theta = None if "Theta" in unusable else theta
        x_l = None if "X_L" in unusable else x_l
        use_nar = self.mode in ("llm_nar", "nar") and x_l is not None
        if self.mode == "llm_nar" and use_nar and theta is not None:
            return self.act_on(positions, self.fuse(positions, theta, x_l)), "llm_nar"
        if x_l is not None and (use_nar or self.mode == "llm" and llm_actions is None):
            with torch.inference_mode():
                logits = self.nar.model.head(torch.from_numpy(np.asarray(x_l, np.float32))).numpy()
            return self.act_on(positions, logits), "nar"
        if llm_actions is not None:
            _, executed, _, _ = resolve_joint_action(self.instance.grid, positions, [int(a) for a in llm_actions])
            return list(executed), "llm"
        raise ValueError("no input to decide on (neither Theta, X_L nor the LLM's actions)"
                         + "".join(f"; {name} has NaN or inf values" for name in unusable))
