"""The tuned LLM's training data: MAPF states, each with CBS's move for every agent (``llm-nar train-llm``).

States come from two sources, as the NAR's aggregate loop does for the GNN-NAR:

- ``cbs``: the states of an optimal CBS plan from the instance's start (labels: the plan's next moves);
- ``nar``: the GNN-NAR's own rollout (shielded, its actions through the environment's rules), each state
  labelled with the first step of a CBS plan from there (DAgger): the LLM also sees states off the expert's
  path. A state CBS cannot solve within the budget is kept and flagged ``labelled: false`` (never trained on);
- ``llm``: the LLM's own rollout (a backend, e.g. the tuned adapter, in the prompt it is evaluated with), its
  answers through the environment's rules, each state labelled by CBS as for ``nar``: the states where the
  tuned LLM goes wrong (into an obstacle, or every agent waiting for another). A rollout stops after
  ``LLM_MAX_STEPS`` steps or once no agent has moved for ``FROZEN_STEPS`` steps: with a deterministic answer
  the rest of a frozen episode would repeat its state. Its instances start one seed on
  (``SEED_OFFSET``), so none of them is a validation instance.

A state is stored, not its prompt: prompts are rebuilt when the data is read (``paper_example``,
``local_examples``), so one file serves both prompts and a prompt change never needs new data. For the
paper's prompt a state also carries the rounds since the session's last reset (every ``ROUNDS_PER_SESSION``
rounds, as ``LlmSession``): their positions and the moves taken, which become the user turns and the
assistant's one-line-per-agent replies of the conversation.

Files: ``DIR/<source>/<cell>/shard-<k>.jsonl.gz``, one JSON state per line (``cell``, ``seed``, ``step``,
``positions``, ``labels`` (action indices, ``core.grid.ACTIONS``), ``labelled``, ``history``:
``[[positions, actions], ...]``), written atomically; existing shards are skipped, so a stopped run resumes.
``DIR/manifest.json`` lists them and is rewritten after every shard.
"""

from __future__ import annotations

import gzip
import json
import os
import sys
from dataclasses import replace
from pathlib import Path
from typing import Iterator, Sequence

from ..core.cbs import CBSOptions, solve_cbs
from ..core.env import MAPFEnv
from ..core.errors import ConfigError
from ..core.grid import ACTION_INDEX, ACTIONS
from ..core.instance import PAPER_AGENTS, PAPER_MAPS, MAPFInstance, cell_name, generate_instance, parse_cell_name
from ..core.plan import plan_actions
from .local_session import open_session
from .prompts import local_step_prompt, local_system_prompt, step_prompt, system_prompt

SOURCES = ("cbs", "nar", "llm")
DEFAULT_SOURCES = ("cbs", "nar")   # ``llm`` needs a backend to roll out: named on purpose
SEED_OFFSET = {"llm": 1}           # instance seed = base + offset + 10,000 x cell + episode
LLM_MAX_STEPS = 16                 # the LLM rollout's states kept per episode (its freezes come early)
FROZEN_STEPS = 2                   # no agent moved for this many steps: the rollout stops
TUNE_SEED_BASE = 4_000_000   # not the evaluation's seeds, the NAR's expert data, nor collect-llm's
ROUNDS_PER_SESSION = 5       # LlmSession's m: the paper's prompt holds the rounds since the last reset


def _label(instance: MAPFInstance, positions, time_limit: float) -> tuple[list[int], bool]:
    res = solve_cbs(replace(instance, starts=tuple(map(tuple, positions))), CBSOptions(time_limit_s=time_limit))
    return (plan_actions(res.paths, 0), True) if res.solved else ([ACTION_INDEX["stay"]] * instance.num_agents, False)


def _with_history(states: list[tuple[list, list[int], bool]], actions: list[list[int]], meta: dict) -> list[dict]:
    """States (positions, labels, labelled) of one episode, each with the rounds since its session's reset."""
    rows = []
    for t, (positions, labels, ok) in enumerate(states):
        start = t - t % ROUNDS_PER_SESSION
        history = [[states[k][0], actions[k]] for k in range(start, t)]
        rows.append(dict(meta, step=t, positions=[list(p) for p in positions], labels=list(labels),
                         labelled=bool(ok), history=history))
    return rows


def episode_states(instance: MAPFInstance, source: str, time_limit: float, nar=None, llm=None,
                   llm_prompt: str = "local", llm_max_steps: int = LLM_MAX_STEPS) -> list[dict]:
    """One episode's states; ``nar`` is the GNN-NAR planner for the ``nar`` source, ``llm`` the LLM backend
    for the ``llm`` source (rolled out in ``llm_prompt``)."""
    meta = {"source": source}
    if source == "cbs":
        plan = solve_cbs(instance, CBSOptions(time_limit_s=time_limit))
        if not plan.solved:
            return []
        horizon = max(len(p) for p in plan.paths) - 1
        states, actions = [], []
        for t in range(horizon):
            positions = [tuple(p[min(t, len(p) - 1)]) for p in plan.paths]
            a = plan_actions(plan.paths, t)
            states.append((positions, a, True))
            actions.append(a)
        return _with_history(states, actions, meta)
    if source == "nar":
        if nar is None:
            raise ConfigError("source 'nar' needs the GNN-NAR planner")
        env = MAPFEnv(instance)
        nar.reset(instance)
        states, actions = [], []
        while not env.done:
            positions = [tuple(p) for p in env.positions]
            labels, ok = _label(instance, positions, time_limit)
            a = nar.act(positions, env.t)
            states.append((positions, labels, ok))
            actions.append(list(a))
            env.step(a)
        return _with_history(states, actions, meta)
    if source == "llm":
        if llm is None:
            raise ConfigError("source 'llm' needs an LLM backend")
        return _with_history(*_llm_rollout(instance, llm, llm_prompt, time_limit, llm_max_steps), meta)
    raise ConfigError(f"source: unknown {source!r} (known: {', '.join(SOURCES)})")


def cell_index(cell: str, cells: Sequence[tuple[int, float, int]]) -> int:
    """The cell's number in the seeds: its place in the paper's 30 cells (whatever list it comes in, so that
    collections split over processes by cells have the seeds of one ``--cells paper`` run), else 30 + its
    place in ``cells``."""
    paper = [cell_name(s, r, n) for s, r in PAPER_MAPS for n in PAPER_AGENTS]
    if cell in paper:
        return paper.index(cell)
    return len(paper) + [cell_name(*c) for c in cells].index(cell)


def _llm_rollout(instance: MAPFInstance, backend, prompt: str, time_limit: float, max_steps: int):
    env = MAPFEnv(instance)
    session = open_session(backend, instance.grid, instance.starts, instance.goals, instance.t_max, prompt=prompt,
                           episode=instance.source)
    states, actions, still = [], [], 0
    try:
        while not env.done and len(states) < max_steps and still < FROZEN_STEPS:
            positions = [tuple(p) for p in env.positions]
            labels, ok = _label(instance, positions, time_limit)
            answer = list(session.step(positions, env.t).actions)   # the reply as parsed (invalid: stay)
            states.append((positions, labels, ok))
            actions.append(answer)
            env.step(answer)
            still = still + 1 if list(env.positions) == positions else 0
    finally:
        session.close()
    return states, actions


def collect_tune_data(root: str | Path, cells: Sequence[tuple[int, float, int]], episodes: int, *,
                      sources: Sequence[str] = DEFAULT_SOURCES, seed: int = TUNE_SEED_BASE, time_limit: float = 5.0,
                      episodes_per_shard: int = 5, progress: bool = True, llm=None, llm_label: str = "",
                      llm_prompt: str = "local", llm_max_steps: int = LLM_MAX_STEPS) -> dict:
    """Write the missing shards under ``root``; returns the manifest. ``llm`` (a backend, described by
    ``llm_label`` in the manifest) rolls out the ``llm`` source."""
    from tqdm import tqdm

    for s in sources:
        if s not in SOURCES:
            raise ConfigError(f"sources: unknown {s!r} (known: {', '.join(SOURCES)})")
    root = Path(root)
    jobs = []
    for source in sources:
        for side, ratio, n in cells:
            cell = cell_name(side, ratio, n)
            ci = cell_index(cell, cells)
            for k in range(0, episodes, episodes_per_shard):
                out = root / source / cell / f"shard-{k // episodes_per_shard:04d}.jsonl.gz"
                if not out.exists():
                    first = seed + SEED_OFFSET.get(source, 0) + 10_000 * ci + k
                    jobs.append((source, side, ratio, n, list(range(first, first + min(episodes_per_shard,
                                                                                       episodes - k))), out))
    nar = None
    if any(j[0] == "nar" for j in jobs):
        from ..nar.planner import NarPlanner   # the shipped GNN-NAR, shielded acting (the planner's defaults)
        nar = NarPlanner()
    if llm is None and any(j[0] == "llm" for j in jobs):
        raise ConfigError("sources: 'llm' needs an LLM backend to roll out (train-llm --rollout-adapter)")
    rollout = {"backend": llm_label, "prompt": llm_prompt, "max_steps": llm_max_steps,
               "frozen_steps": FROZEN_STEPS, "seed_offset": SEED_OFFSET["llm"]} if "llm" in sources else None
    with tqdm(total=sum(len(j[4]) for j in jobs), desc="tune-data episodes", disable=not progress) as bar:
        for source, side, ratio, n, seeds, out in jobs:
            out.parent.mkdir(parents=True, exist_ok=True)
            tmp = out.with_name(out.name + ".tmp")
            with gzip.open(tmp, "wt", encoding="utf-8") as f:
                for s in seeds:
                    instance = generate_instance(side, ratio, n, s)
                    for row in episode_states(instance, source, time_limit, nar, llm, llm_prompt, llm_max_steps):
                        f.write(json.dumps(dict(row, cell=cell_name(side, ratio, n), seed=s)) + "\n")
                    bar.update()
            os.replace(tmp, out)
            write_manifest(root, seed, time_limit, rollout)
    if not jobs and (root / "manifest.json").is_file():
        print(f"nothing to collect: every shard is already in {root}", file=sys.stderr)
        return json.loads((root / "manifest.json").read_text())
    return write_manifest(root, seed, time_limit, rollout)


def write_manifest(root: Path, seed: int, time_limit: float, llm_rollout: dict | None = None) -> dict:
    """The manifest of every shard under ``root``; ``llm_rollout`` (how the ``llm`` source was rolled out) is
    kept from the existing manifest when not given. Written through a per-process temporary file, so two
    collections on different cells can share ``root``."""
    old = root / "manifest.json"
    if llm_rollout is None and old.is_file():
        llm_rollout = json.loads(old.read_text()).get("llm_rollout")
    shards = []
    for path in sorted(root.glob("*/*/shard-*.jsonl.gz")):
        rows = list(read_states(path))
        shards.append({"file": str(path.relative_to(root)), "source": path.parts[-3], "cell": path.parts[-2],
                       "episodes": len({r["seed"] for r in rows}), "states": len(rows),
                       "labelled": sum(r["labelled"] for r in rows)})
    per_cell: dict[str, dict[str, int]] = {}
    for sh in shards:
        per_cell.setdefault(sh["source"], {}).setdefault(sh["cell"], 0)
        per_cell[sh["source"]][sh["cell"]] += sh["episodes"]
    manifest = {"kind": "llm-tune-states", "seed": seed,
                "episodes_per_cell": {src: max(c.values()) for src, c in sorted(per_cell.items())},
                "cbs_time_limit_s": time_limit,
                "rounds_per_session": ROUNDS_PER_SESSION, **({"llm_rollout": llm_rollout} if llm_rollout else {}),
                "shards": shards,
                "states": sum(s["states"] for s in shards), "labelled": sum(s["labelled"] for s in shards)}
    tmp = root / f"manifest.json.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(manifest, indent=1))
    os.replace(tmp, root / "manifest.json")
    return manifest


def read_states(path: str | Path) -> Iterator[dict]:
    with gzip.open(path, "rt", encoding="utf-8") as f:
        for line in f:
            if line.strip():
                yield json.loads(line)


def load_states(root: str | Path) -> list[dict]:
    """Every state of a data directory, in the manifest's order (a shard of a stopped run is left out)."""
    root = Path(root)
    try:
        manifest = json.loads((root / "manifest.json").read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{root}: no readable manifest.json ({exc}); collect the data first") from None
    rows = []
    for shard in manifest["shards"]:
        rows += read_states(root / shard["file"])
    return rows


# ------------------------------------------------------------------------------------ prompts of a state
def _instance(row: dict) -> MAPFInstance:
    side, ratio, n = parse_cell_name(row["cell"])
    return generate_instance(side, ratio, n, int(row["seed"]))


def _reply(actions: Sequence[int]) -> str:
    return "\n".join(f"Agent {i + 1}: {ACTIONS[a]}" for i, a in enumerate(actions))


def paper_example(row: dict, instance: MAPFInstance | None = None) -> tuple[list[dict], list[str], list[int]]:
    """The paper's conversation at this state (system, the rounds since the reset, the step's user turn), the
    answer prefix of every agent and their targets, as ``LlmSession`` and scored decoding send them."""
    inst = instance or _instance(row)
    goals = list(inst.goals)
    msgs = [{"role": "system", "content": system_prompt(inst.grid)}]
    start = row["step"] - len(row["history"])
    for k, (positions, actions) in enumerate(row["history"]):
        msgs.append({"role": "user", "content": step_prompt([tuple(p) for p in positions], goals, start + k,
                                                            inst.t_max)})
        msgs.append({"role": "assistant", "content": _reply(actions)})
    msgs.append({"role": "user", "content": step_prompt([tuple(p) for p in row["positions"]], goals, row["step"],
                                                        inst.t_max)})
    n = len(goals)
    return msgs, [f"Agent {i + 1}:" for i in range(n)], list(row["labels"])


def local_examples(row: dict, instance: MAPFInstance | None = None, next_cells: bool = False
                   ) -> tuple[list[list[dict]], list[str], list[int]]:
    """Every agent's local conversation at this state (``LocalLlmSession``; ``next_cells``: its ``local-next``
    prompt), answer prefixes and targets."""
    inst = instance or _instance(row)
    positions = [tuple(p) for p in row["positions"]]
    system = {"role": "system", "content": local_system_prompt()}
    convs = [[system, {"role": "user", "content": local_step_prompt(inst.grid, positions, list(inst.goals), i,
                                                                    row["step"], inst.t_max, next_cells=next_cells)}]
             for i in range(len(positions))]
    return convs, [f"Agent {i + 1}:" for i in range(len(positions))], list(row["labels"])
