#!/usr/bin/env python3
"""Build ``smollm2_replies.json``: real free-text replies of the embedded SmolLM2 to the session's prompts,
with the state each answered and the parse they get now (the expected values of test_parse).

The agents walk along the CBS plan of seeded instances (``generate_instance``) while an ``LlmSession`` with
free decoding (fp32 and bf16) answers every step; each distinct reply is kept once.

    python test/data/llm/make_reply_corpus.py            # about 5 minutes on one core

Review the diff of the JSON file before committing it: the expected parses are whatever the parser says.
"""

import argparse
import json
from pathlib import Path

from llm_nar_ros.core.cbs import CBSOptions, solve_cbs
from llm_nar_ros.core.instance import generate_instance
from llm_nar_ros.llm.backends.embedded import EmbeddedBackend
from llm_nar_ros.llm.parse import parse_reply
from llm_nar_ros.llm.session import LlmSession

OUT = Path(__file__).with_name("smollm2_replies.json")
SCENES = [(8, 0.0, 2), (8, 0.1, 4), (16, 0.1, 8), (20, 0.0, 10)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=2, help="instances per scene (seeds 0..S-1)")
    ap.add_argument("--steps", type=int, default=6, help="steps per instance")
    args = ap.parse_args()
    print(f"seeds 0..{args.seeds - 1}")
    corpus, seen = [], set()
    for dtype in ("float32", "bfloat16"):
        backend = EmbeddedBackend(constrained_moves=False, dtype=dtype)
        for side, ratio, n in SCENES:
            for seed in range(args.seeds):
                inst = generate_instance(side, ratio, n, seed)
                plan = solve_cbs(inst, CBSOptions(time_limit_s=30.0)).paths
                session = LlmSession(backend, inst.grid, inst.goals, t_max=inst.t_max)
                for t in range(args.steps):
                    pos = [tuple(p[min(t, len(p) - 1)]) for p in plan]
                    r = session.step(pos, t)
                    text = r.reply.text if r.reply else ""
                    if text in seen:
                        continue
                    seen.add(text)
                    res = parse_reply(text, inst.grid, pos)
                    corpus.append({"side": side, "obstacles": ratio, "agents": n, "seed": seed, "dtype": dtype,
                                   "step": t, "positions": [list(p) for p in pos], "reply": text,
                                   "actions": res.actions, "valid": res.valid, "reasons": res.reasons,
                                   "duplicates": res.duplicates, "extra": res.extra})
        backend.close()
    OUT.write_text(json.dumps(corpus, indent=1) + "\n")
    print(f"wrote {OUT}: {len(corpus)} replies")


if __name__ == "__main__":
    main()
