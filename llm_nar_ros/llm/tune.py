"""Task-tuning the embedded LLM on CBS's moves: LoRA (``peft``) on SmolLM2, the loss on the move tokens only.

One training step is one MAPF state in one of the two prompts the planner sends (``tune_data``): the paper's
conversation with every agent's answer prefix ``Agent i:`` as a branch, or every agent's local conversation
as a branch after the shared system prompt. All branches go through the model in one pass under the tree
mask of scored decoding (``scoring.tree_mask``: a branch sees the shared prefix and itself, never another
branch), with the same position ids, so what is trained is exactly what ``score_moves`` reads: the
full-vocabulary log-probability of CBS's move word after each agent's answer prefix. The loss is its mean
cross-entropy over the state's agents (``test_tune`` checks that the training pass's log-probabilities are
``score_moves``'s).

Everything is seeded: the state and prompt of step k come from ``(seed, k)`` alone, so a resumed run takes
the same examples it would have taken without the stop. ``OUT/last/`` (the adapter, the optimiser and
``state.json``) is replaced atomically every ``save_every`` steps; ``OUT/adapter/`` is the final adapter
(``peft`` format: ``adapter_config.json``, ``adapter_model.safetensors``), ``OUT/history.json`` the loss
and validation figures, ``OUT/learning_curve.png`` their plot.
"""

from __future__ import annotations

import inspect
import json
import math
import os
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from ..core.errors import ConfigError
from ..core.grid import ACTIONS
from .backends.scoring import MOVE_WORDS, common_prefix, tree_mask
from .local_session import LOCAL_PROMPTS
from .tune_data import load_states, local_examples, paper_example

PROMPT_KINDS = ("paper", *LOCAL_PROMPTS)
LORA_TARGETS = ("q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj")


@dataclass
class TuneOptions:
    steps: int = 1500
    lr: float = 2e-4
    warmup: int = 50
    rank: int = 8
    alpha: int = 16
    prompts: tuple[str, ...] = ("paper", "local")   # step k uses prompts[k % len(prompts)]
    max_tokens: int = 1536                    # the paper's prompt drops its oldest rounds to fit
    local_agents: int = 4                     # a local step trains this many of the state's agents (branches)
    prefix_grad: bool = False                 # back-propagate through the shared prefix too (branch_logits)
    val_every_seed: int = 10                  # instances with seed % 10 == 0 are validation only
    val_states: int = 24
    eval_every: int = 100
    save_every: int = 25
    seed: int = 0
    threads: int = 2
    weight_decay: float = 0.0
    init_adapter: Optional[str] = None        # start from this adapter's weights (rank and alpha as saved)
    source_weights: Optional[dict] = None     # a step's state is drawn with probability ~ its source's weight


class TuneError(ConfigError):
    """Training cannot start: no data, or ``--out`` holds a run with other settings."""


# ------------------------------------------------------------------------------------ one pass, with grad
def branch_logits(be, prompts: Sequence[tuple[list[int], list[int]]], prefix_grad: bool = False):
    """Logits (n, vocab) after each (prompt ids, answer ids) pair in one pass: the shared prefix causal, then
    every branch under the tree mask, positions as ``score_moves`` gives them.

    ``prefix_grad=False``: the shared prefix is fed without gradients (its keys and values, computed with the
    adapter, are constants of the step) and only the branches are back-propagated. With the paper's prompt the
    prefix is nearly all the tokens (the map, the rounds since the reset) and the branches a few tokens per
    agent, so a step costs little more than the forward pass; the gradient then misses how the adapter changes
    the prefix's keys and values, which the branches' own layers still learn to read.
    """
    torch = be._torch
    id_lists = [list(p) + list(a) for p, a in prompts]
    shared = min(common_prefix(id_lists), min(len(p) for p, _ in prompts))
    branches = [ids[shared:] for ids in id_lists]
    lens = [len(b) for b in branches]
    pos = []
    for b in lens:
        pos += list(range(shared, shared + b))
    feed = [t for b in branches for t in b]
    if prefix_grad:
        tree = tree_mask(shared, lens, 0)[0, 0]                        # (B, shared + B)
        total = shared + sum(lens)
        mask = torch.zeros((total, total), dtype=torch.bool)
        mask[:shared, :shared] = torch.tril(torch.ones((shared, shared), dtype=torch.bool))
        mask[shared:] = tree
        out = be._base(input_ids=torch.tensor([id_lists[0][:shared] + feed], dtype=torch.long),
                       attention_mask=mask[None, None], position_ids=torch.tensor([list(range(shared)) + pos]),
                       use_cache=False)
        h = out.last_hidden_state[0, shared:]                          # (B, width)
    else:
        kw = "cache" if "cache" in inspect.signature(be._base.forward).parameters else "past_key_values"
        with torch.no_grad():
            pre = be._base(input_ids=torch.tensor([id_lists[0][:shared]], dtype=torch.long), use_cache=True)
        cache = getattr(pre, "cache", None) or pre.past_key_values
        out = be._base(input_ids=torch.tensor([feed], dtype=torch.long), attention_mask=tree_mask(shared, lens, 0),
                       position_ids=torch.tensor([pos], dtype=torch.long), use_cache=True, **{kw: cache})
        h = out.last_hidden_state[0]                                   # (B, width)
    lasts = np.cumsum(lens) - 1
    return be._head(h[torch.from_numpy(lasts)]).float()                # (n, vocab)


def example_tokens(be, row: dict, kind: str, max_tokens: int) -> tuple[list[tuple[list[int], list[int]]], list[int]]:
    """The (prompt ids, answer ids) of every agent and the move word indices to learn, for one state."""
    if kind == "paper":
        row = dict(row)
        while True:
            msgs, answers, labels = paper_example(row)
            prompts = be.move_prompts([msgs] * len(answers), answers)
            size = len(prompts[0][0]) + sum(len(a) for _, a in prompts)
            if size <= max_tokens or not row["history"]:
                break
            row["history"] = row["history"][1:]    # the oldest round first
        return prompts, labels
    if kind in LOCAL_PROMPTS:
        convs, answers, labels = local_examples(row, next_cells=kind == "local-next")
        return be.move_prompts(convs, answers), labels
    raise ConfigError(f"prompt: unknown {kind!r} (known: {', '.join(PROMPT_KINDS)})")


def word_indices(labels: Sequence[int]) -> np.ndarray:
    """Action indices (``core.grid.ACTIONS``) as indices into the scored move words (``MOVE_WORDS``)."""
    return np.array([MOVE_WORDS.index(ACTIONS[a]) for a in labels], dtype=np.int64)


def move_loss(be, prompts, labels, prefix_grad: bool = False):
    """(loss, the 5-way log-probs (n, 5) in MOVE_WORDS order, as numpy): mean cross-entropy of CBS's move word
    (``labels``: action indices) over the full vocabulary."""
    torch = be._torch
    logp = branch_logits(be, prompts, prefix_grad).log_softmax(-1)
    target = be._move_index[torch.from_numpy(word_indices(labels))]
    loss = -logp.gather(1, target[:, None]).mean()
    return loss, logp[:, be._move_index].detach().numpy()


# ------------------------------------------------------------------------------------ the run
def split_states(rows: list[dict], val_every_seed: int) -> tuple[list[dict], list[dict]]:
    rows = [r for r in rows if r["labelled"]]
    val = [r for r in rows if int(r["seed"]) % val_every_seed == 0]
    train = [r for r in rows if int(r["seed"]) % val_every_seed != 0]
    return train, val


def source_probabilities(rows: list[dict], weights: Optional[dict]) -> Optional[np.ndarray]:
    """Each row's probability of being a step's state under per-source weights (None: uniform over rows)."""
    if not weights:
        return None
    sources = {r.get("source", "cbs") for r in rows}
    unknown = sorted(set(weights) - sources)
    if unknown:
        raise TuneError(f"source_weights: no training state of source {', '.join(unknown)} "
                        f"(the data has {', '.join(sorted(sources))})")
    w = np.array([float(weights.get(r.get("source", "cbs"), 1.0)) for r in rows])
    if not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
        raise TuneError(f"source_weights: must be >= 0 and not all 0, got {weights}")
    return w / w.sum()


def attach_lora(be, rank: int, alpha: int):
    """Wrap the backend's model in a LoRA adapter (in place: the backend's decoder and head stay the ones
    it calls)."""
    from peft import LoraConfig, get_peft_model

    cfg = LoraConfig(r=rank, lora_alpha=alpha, lora_dropout=0.0, bias="none", task_type="CAUSAL_LM",
                     target_modules=list(LORA_TARGETS))
    return get_peft_model(be.model, cfg)


def write_dir_atomically(final: Path, write) -> None:
    """``write(d)`` fills a fresh sibling directory ``d``, which then replaces ``final`` (a stop leaves either
    the old directory or the new one, never half of one)."""
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.with_name(final.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    write(tmp)
    old = final.with_name(final.name + ".old")
    if final.exists():
        os.replace(final, old)
    os.replace(tmp, final)
    if old.exists():
        shutil.rmtree(old)


def evaluate_moves(be, rows: list[dict], prompts: Sequence[str], max_tokens: int) -> dict:
    """Mean loss and move accuracy (argmax of the five words = CBS's move) per prompt kind."""
    torch = be._torch
    out = {}
    with torch.no_grad():
        for kind in dict.fromkeys(prompts):   # a kind given twice (to weigh it) is measured once
            losses, hits, n = [], 0, 0
            for row in rows:
                toks, labels = example_tokens(be, row, kind, max_tokens)
                loss, logp5 = move_loss(be, toks, labels)
                losses.append(float(loss))
                hits += int((logp5.argmax(1) == word_indices(labels)).sum())
                n += len(labels)
            out[kind] = {"loss": float(np.mean(losses)) if losses else None, "accuracy": hits / n if n else None}
    return out


def train_llm(data: str | Path, out: str | Path, options: TuneOptions, *, model_path: Optional[str] = None,
              progress: bool = True, log=print) -> dict:
    """Train (or resume) a LoRA adapter; returns the history."""
    import torch
    from tqdm import tqdm

    from .backends.embedded import EmbeddedBackend

    out = Path(out)
    train, val = split_states(load_states(data), options.val_every_seed)
    if not train:
        raise TuneError(f"{data}: no labelled training states")
    rng_val = np.random.default_rng([options.seed, 1])
    val = [val[i] for i in sorted(rng_val.choice(len(val), min(options.val_states, len(val)), replace=False))] \
        if val else []
    settings = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(options).items()}
    state_file = out / "last" / "state.json"
    history: dict = {"settings": settings, "data": str(data), "train_states": len(train), "val_states": len(val),
                     "loss": [], "val": [], "machine": _machine()}
    step = 0
    if state_file.is_file():
        saved = json.loads(state_file.read_text())
        fixed = {k: v for k, v in saved["history"]["settings"].items() if k not in ("steps", "eval_every",
                                                                                    "save_every", "threads")}
        now = {k: v for k, v in settings.items() if k in fixed}
        if fixed != now:
            diff = sorted(k for k in fixed if fixed[k] != now.get(k))
            raise TuneError(f"{out}: holds a run with other settings ({', '.join(diff)}); use another --out")
        history, step = saved["history"], int(saved["step"])
        history["settings"] = settings
    be = EmbeddedBackend(model_path=model_path, dtype="float32", threads=options.threads, decoding="scored")
    model = attach_lora(be, options.rank, options.alpha)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=options.lr, weight_decay=options.weight_decay)
    if step:
        from peft import set_peft_model_state_dict
        from peft.utils import load_peft_weights

        set_peft_model_state_dict(model, load_peft_weights(str(out / "last"), device="cpu"))
        if (out / "last" / "optimizer.pt").is_file():
            opt.load_state_dict(torch.load(out / "last" / "optimizer.pt", weights_only=True))
            log(f"resuming {out} at step {step}")
        else:   # a checkpoint copied without its optimiser (the shipped adapter's): fresh moments
            log(f"resuming {out} at step {step} without the optimiser's state (fresh moments)")
    elif options.init_adapter:
        from peft import set_peft_model_state_dict
        from peft.utils import load_peft_weights

        init = Path(options.init_adapter)
        try:
            saved_cfg = json.loads((init / "adapter_config.json").read_text())
            weights = load_peft_weights(str(init), device="cpu")
        except (OSError, ValueError) as exc:
            raise TuneError(f"init_adapter: {init} is not a readable peft adapter ({exc})") from None
        if (saved_cfg.get("r"), saved_cfg.get("lora_alpha")) != (options.rank, options.alpha):
            raise TuneError(f"init_adapter: {init} has rank {saved_cfg.get('r')} and alpha "
                            f"{saved_cfg.get('lora_alpha')}, not --rank {options.rank} --alpha {options.alpha}")
        set_peft_model_state_dict(model, weights)
        log(f"starting from the adapter {init}")
    torch.manual_seed(options.seed)

    def lr_at(k: int) -> float:
        if k < options.warmup:
            return options.lr * (k + 1) / options.warmup
        frac = (k - options.warmup) / max(1, options.steps - options.warmup)
        return options.lr * 0.5 * (1 + math.cos(math.pi * min(1.0, frac)))

    def save(k: int) -> None:
        def write(d: Path) -> None:
            model.save_pretrained(d)
            torch.save(opt.state_dict(), d / "optimizer.pt")
            (d / "state.json").write_text(json.dumps({"step": k, "history": history}))
        write_dir_atomically(out / "last", write)
        (out / "history.json").write_text(json.dumps(history, indent=1))

    out.mkdir(parents=True, exist_ok=True)
    model.train()
    bar = tqdm(total=options.steps, initial=step, desc="train-llm steps", disable=not progress)
    t0 = time.perf_counter()
    pick = source_probabilities(train, options.source_weights)
    while step < options.steps:
        rng = np.random.default_rng([options.seed, step])
        kind = options.prompts[step % len(options.prompts)]
        row = train[int(rng.integers(len(train)) if pick is None else rng.choice(len(train), p=pick))]
        toks, labels = example_tokens(be, row, kind, options.max_tokens)
        if kind != "paper" and len(labels) > options.local_agents:
            keep = sorted(rng.choice(len(labels), options.local_agents, replace=False))
            toks, labels = [toks[i] for i in keep], [labels[i] for i in keep]
        for g in opt.param_groups:
            g["lr"] = lr_at(step)
        loss, logp5 = move_loss(be, toks, labels, options.prefix_grad)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        acc = float((logp5.argmax(1) == word_indices(labels)).mean())
        history["loss"].append({"step": step, "prompt": kind, "loss": round(loss.item(), 5), "accuracy": acc,
                                "tokens": len(toks[0][0]) + sum(len(a) for _, a in toks), "agents": len(labels)})
        step += 1
        bar.update()
        bar.set_postfix(loss=f"{loss.item():.3f}", kind=kind)
        if val and (step % options.eval_every == 0 or step == options.steps):
            model.eval()
            history["val"].append({"step": step, **evaluate_moves(be, val, options.prompts, options.max_tokens)})
            model.train()
            log(f"step {step}: validation {history['val'][-1]}")
        if step % options.save_every == 0 or step == options.steps:
            history["train_s"] = history.get("train_s", 0.0) + time.perf_counter() - t0
            t0 = time.perf_counter()
            save(step)
    bar.close()
    model.eval()
    write_dir_atomically(out / "adapter", lambda d: model.save_pretrained(d))
    (out / "history.json").write_text(json.dumps(history, indent=1))
    plot_learning_curve(history, out / "learning_curve.png")
    be.close()
    return history


def _machine() -> str:
    """The CPU this ran on, as /proc/cpuinfo names it (the platform's machine type elsewhere)."""
    import platform

    name = platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{name}, {os.cpu_count()} CPUs, no GPU"


def plot_learning_curve(history: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    for kind in PROMPT_KINDS:
        pts = [(r["step"], r["loss"]) for r in history["loss"] if r["prompt"] == kind]
        if not pts:
            continue
        s, v = np.array(pts).T
        w = max(1, len(v) // 40)
        smooth = np.convolve(v, np.ones(w) / w, mode="valid")
        ax1.plot(s[w - 1:], smooth, label=f"{kind} prompt (train, mean of {w})")
        vals = [(r["step"], r[kind]["loss"], r[kind]["accuracy"]) for r in history["val"] if kind in r]
        if vals:
            vs, vl, va = np.array(vals).T
            ax1.plot(vs, vl, "o--", label=f"{kind} prompt (validation)")
            ax2.plot(vs, 100 * va, "o-", label=f"{kind} prompt")
    ax1.set_xlabel("step (one state)")
    ax1.set_ylabel("cross-entropy of CBS's move")
    ax1.legend(fontsize=8)
    ax2.set_xlabel("step")
    ax2.set_ylabel("validation: move = CBS's (%)")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.suptitle("train-llm: LoRA on SmolLM2-135M-Instruct, CBS's moves")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


__all__ = ["TuneOptions", "TuneError", "train_llm", "branch_logits", "example_tokens", "move_loss", "attach_lora",
           "evaluate_moves", "plot_learning_curve", "MOVE_WORDS"]
