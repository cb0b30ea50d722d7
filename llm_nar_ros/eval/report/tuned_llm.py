"""The report's "Tuned LLM" section: SmolLM2 with the LoRA adapter of ``llm-nar train-llm`` alone on the paper's
cells, beside the untuned model and the paper's GPT-3.5-turbo rows (Tables I and II), with its learning curve;
then LLM-NAR with the fusion retrained on it (``tuned_fusion.py``).

Reads ``tuned-llm/llm-*.jsonl`` (``llm-nar evaluate --planner llm --llm-adapter ... --out
bench/results/tuned-llm --record``) and ``tuned-llm/history.json`` (the shipped adapter's training history);
a missing file gives a line saying how to make it.
"""

from __future__ import annotations

import statistics

from ..evaluate import paper_cells
from ..formats import num, paper_pct, table
from ..paper import AVERAGE_STEP, SUCCESS_RATE
from .results import LLM, Results, read_json
from .stats import per_cell
from .tuned_fusion import p50_ms, section_tuned_fusion, tuned_llm_files

TUNED_DIR = "tuned-llm"
GPT = "GPT-3.5-turbo"
ADAPTER = "llm_nar_ros/weights/smollm2-mapf-lora"


def _label(rel: str, rows: list[dict]) -> str:
    cfg = rows[0].get("config", {})
    adapter = str(cfg.get("adapter") or "?").rstrip("/").rsplit("/", 1)[-1]
    unstick = f", unstick {cfg['unstick']}" if cfg.get("unstick") else ""
    return f"SmolLM2 + {adapter}, {cfg.get('prompt', 'paper')} prompt, {cfg.get('decoding', '?')}{unstick}"


# (adapter, its training history and learning curve under tuned-llm/): the first run, its DAgger round, and
# that round continued on the local-next prompt
HISTORIES = ((ADAPTER, "history.json", "learning_curve.png"),
             (ADAPTER + "-dagger", "history-dagger.json", "learning_curve-dagger.png"),
             (ADAPTER + "-next", "history-next.json", "learning_curve-next.png"))


def _history_lines(res: Results, link: str) -> list[str]:
    lines = []
    for i, (adapter, name, png) in enumerate(HISTORIES):
        hist = read_json(res.root / TUNED_DIR / name)
        if not isinstance(hist, dict) or not hist.get("loss"):
            if i == 0:
                lines += [f"`{TUNED_DIR}/{name}` is missing: copy the shipped adapter's ({adapter}/history.json).",
                          ""]
            continue
        s = hist["settings"]
        val = hist["val"][-1] if hist.get("val") else {}
        acc = ", ".join(f"{k} prompt {100 * v['accuracy']:.1f}%" for k, v in val.items() if isinstance(v, dict))
        first = hist["val"][0] if hist.get("val") else {}
        first_acc = ", ".join(f"{k} {100 * v['accuracy']:.1f}%" for k, v in first.items() if isinstance(v, dict))
        start = (f"from `{s['init_adapter']}`, " if s.get("init_adapter") else "")
        weights = (" (a state drawn by source weight " + ", ".join(f"{src} {w:g}" for src, w in
                                                                   s["source_weights"].items()) + ", others 1)"
                   if s.get("source_weights") else "")
        lines += [f"Training `{adapter}` (`{adapter}/README.md`): {start}LoRA rank {s['rank']} (alpha {s['alpha']}) "
                  f"on every projection of SmolLM2-135M-Instruct, {len(hist['loss'])} steps of one state each "
                  f"(prompts {', '.join(s['prompts'])} in turn), lr {s['lr']:g}, on {hist['train_states']} "
                  f"CBS-labelled states{weights}; {hist.get('train_s', 0) / 60:.0f} min on "
                  f"{hist.get('machine', '?')}. Validation ({hist['val_states']} states of held-out instances), "
                  f"the move = CBS's: {acc} at step {val.get('step', '?')} (step {first.get('step', '?')}: "
                  f"{first_acc}).", "",
                  f"![train-llm learning curve of {adapter}]({link}/{TUNED_DIR}/{png})", ""]
    return lines


def same_seeds(runs: list[list[dict]]) -> list[list[dict]]:
    """Each run's episodes cut to the seeds, cell by cell, that every run holding the cell has."""
    seeds: dict[str, set] = {}
    for rows in runs:
        mine: dict[str, set] = {}
        for r in rows:
            mine.setdefault(r["cell"], set()).add(r["seed"])
        for cell, got in mine.items():
            seeds[cell] = seeds[cell] & got if cell in seeds else got
    return [[r for r in rows if r["seed"] in seeds[r["cell"]]] for rows in runs]


def _all_episodes(rel: str, rows: list[dict], cells) -> list[str]:
    """A run with more episodes than the others share: its own table, every episode it has."""
    summary = per_cell(rows, cells)
    label, out, mine = _label(rel, rows), [], []
    for c in cells:
        row = summary.get(c.name)
        if row is None or not row["episodes"]:
            continue
        key = (c.side, c.ratio, c.agents)
        mine.append((row, key))
        bold = "**" if row["success"] >= SUCCESS_RATE[GPT][key] else ""
        out.append([c.name, str(row["episodes"]), bold + paper_pct(row["success"]) + bold,
                    paper_pct(SUCCESS_RATE[GPT][key]), num(row["avg_step"], 2), num(AVERAGE_STEP[GPT][key], 2)])
    won = sum(row["success"] >= SUCCESS_RATE[GPT][key] for row, key in mine)
    seeds = sorted({r["seed"] for r in rows})
    mean = statistics.fmean(r["success"] for r, _ in mine)
    gpt = statistics.fmean(SUCCESS_RATE[GPT][k] for _, k in mine)
    return ([f"{label} on every episode it has (`{rel}`, seeds {seeds[0]}..{seeds[-1]}; bold: at or above "
             f"{GPT}'s success):", ""]
            + table(["cell", "episodes", "success %", f"{GPT} success %", "avg step", f"{GPT} avg step"], out)
            + ["", f"- Over its {len(mine)} cells: mean success {100 * mean:.2f}% ({GPT}: {100 * gpt:.2f}%); at or "
               f"above {GPT} on {won} of the {len(mine)} cells, on all its episodes."])


def section_tuned_llm(res: Results, link: str) -> list[str]:
    lines = ["## Tuned LLM", "",
             "SmolLM2-135M-Instruct task-tuned on CBS's moves (`llm-nar train-llm`, LoRA), run alone as the "
             "paper's LLM baseline is: every agent's move from the LLM, the environment's rules the only shield.", ""]
    lines += _history_lines(res, link)
    files = tuned_llm_files(res)
    if not files:
        return lines + [f"No episodes of the tuned LLM yet: `llm-nar evaluate --planner llm --llm-decoding scored "
                        f"--llm-prompt local --llm-adapter {ADAPTER} --out bench/results/{TUNED_DIR} --record "
                        "--tag tuned-local`.", ""] + section_tuned_fusion(res, link)
    cells = paper_cells()
    untuned = per_cell(res.rows(LLM), cells) if res.has(LLM) else {}
    files = sorted(files, key=lambda rel: (str(res.episodes[rel][0].get("config", {}).get("adapter")), rel))
    same = same_seeds([res.episodes[rel] for rel in files])   # the tuned runs compared on the same episodes
    runs = [(rel, per_cell(rows, cells)) for rel, rows in zip(files, same)]
    ran = [c for c in cells if any(summary.get(c.name, {}).get("episodes") for _, summary in runs)]
    header = ["cell", f"{GPT} (paper)", "untuned SmolLM2 (ours)"] + [_label(rel, res.episodes[rel]) for rel in files]
    rows_sr, rows_as = [], []
    beats = {rel: [0, 0] for rel in files}
    for c in ran:
        key = (c.side, c.ratio, c.agents)
        base = untuned.get(c.name) if untuned.get(c.name, {}).get("episodes") else None
        sr = [c.name, paper_pct(SUCCESS_RATE[GPT][key]), paper_pct(base["success"]) if base else "-"]
        avs = [c.name, num(AVERAGE_STEP[GPT][key], 2), num(base["avg_step"], 2) if base else "-"]
        for rel, summary in runs:
            row = summary.get(c.name)
            if row is None or not row["episodes"]:
                sr.append("-")
                avs.append("-")
                continue
            ok = row["success"] >= SUCCESS_RATE[GPT][key]
            beats[rel][0] += ok
            beats[rel][1] += 1
            sr.append(("**" if ok else "") + paper_pct(row["success"]) + ("**" if ok else "")
                      + f" ({row['episodes']} ep.)")
            avs.append(num(row["avg_step"], 2))
        rows_sr.append(sr)
        rows_as.append(avs)
    lines += ["Success rate in % (Table I's measure; bold: at or above GPT-3.5-turbo's):", ""]
    lines += table(header, rows_sr) + [""]
    lines += ["Average step (Table II's measure, a fraction of T_max; lower is better):", ""]
    lines += table(header, rows_as) + [""]
    def mean_of(summary: dict, cells_run) -> str:
        vals = [summary[c.name]["success"] for c in cells_run if summary.get(c.name, {}).get("episodes")]
        return f"{100 * statistics.fmean(vals):.2f}%" if vals else "-"

    # means over the cells every tuned run covers: a run on fewer cells is not set against means of others
    shared = [c for c in ran if all(summary.get(c.name, {}).get("episodes") for _, summary in runs)]
    if shared:
        gpt = statistics.fmean(SUCCESS_RATE[GPT][(c.side, c.ratio, c.agents)] for c in shared)
        every = "these" if len(shared) == len(ran) else "the"
        lines.append(f"- Mean success over {every} {len(shared)} cells every tuned run covers (the same episodes): "
                     f"GPT-3.5-turbo {100 * gpt:.2f}% (paper), untuned SmolLM2 {mean_of(untuned, shared)}, "
                     + ", ".join(f"{_label(rel, res.episodes[rel])} {mean_of(summary, shared)}"
                                 for rel, summary in runs) + ".")
    for rel, summary in runs:
        mine = [c for c in ran if summary.get(c.name, {}).get("episodes")]
        if len(mine) != len(shared):
            gpt = statistics.fmean(SUCCESS_RATE[GPT][(c.side, c.ratio, c.agents)] for c in mine)
            lines.append(f"- {_label(rel, res.episodes[rel])} over all its {len(mine)} cells: "
                         f"{mean_of(summary, mine)} (GPT-3.5-turbo on them: {100 * gpt:.2f}%).")
    for rel, rows in zip(files, same):
        if len(res.episodes[rel]) > len(rows):
            lines += [""] + _all_episodes(rel, res.episodes[rel], cells)
    for rel in files:
        won, n = beats[rel]
        lines.append(f"- {_label(rel, res.episodes[rel])} (`{rel}`): at or above GPT-3.5-turbo on {won} of the "
                     f"{n} cells it ran on (the episodes of the tables above); per step (the planner's time, "
                     f"median of the episodes' p50s) {p50_ms(res.episodes[rel])} on this CPU.")
    return lines + [""] + section_tuned_fusion(res, link)
