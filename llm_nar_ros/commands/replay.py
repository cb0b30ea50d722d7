"""``llm-nar replay``: a planner re-run on the states of a recorded bag, its joint actions beside the recorded ones."""

from __future__ import annotations

import json

from .options import planner_from_args

def add_replay(sub) -> None:
    p = sub.add_parser("replay", help="re-run a planner on the states of a recorded bag",
                       description="Re-run a planner on every mapf/state recorded in a rosbag2 directory and "
                                   "print, per step, the recorded and the recomputed joint action.")
    p.add_argument("bag", help="rosbag2 directory (metadata.yaml + .mcap or .db3)")
    p.add_argument("--planner", choices=("expert",), default="expert")
    p.add_argument("--params", help="params file of the run (default: the fleet block embedded in the bag)")
    p.add_argument("--json", action="store_true", help="one JSON object per step, then a summary object")
    p.add_argument("--strict", action="store_true", help="exit 1 when any step differs")
    p.set_defaults(func=_cmd_replay)


def _cmd_replay(args) -> int:
    from ..bags.offline import replay
    from ..core.grid import ACTIONS

    rows = replay(args.bag, planner_from_args(args), args.params)
    differ = [r for r in rows if not r.same]
    names = lambda acts: " ".join(ACTIONS[a] for a in acts) if acts is not None else "-"  # noqa: E731
    if args.json:
        for r in rows:
            print(json.dumps({"episode": r.episode, "step": r.step, "positions": [list(p) for p in r.positions],
                              "recorded": list(r.recorded) if r.recorded is not None else None,
                              "recomputed": list(r.recomputed), "same": r.same}))
    else:
        print(f"{'step':>4}  {'same':4}  recorded | recomputed")
        for r in rows:
            print(f"{r.step:>4}  {'yes' if r.same else 'NO':4}  {names(r.recorded)} | {names(r.recomputed)}")
    summary = {"bag": args.bag, "planner": args.planner, "steps": len(rows), "same": len(rows) - len(differ),
               "differ": len(differ), "episodes": len({r.episode for r in rows})}
    print(json.dumps(summary) if args.json else
          f"{summary['steps']} steps in {summary['episodes']} episode(s): {summary['same']} identical, "
          f"{summary['differ']} differ")
    return 1 if args.strict and differ else 0
