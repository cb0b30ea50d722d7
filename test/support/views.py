"""Checks of a recorded run's views (fleet_view's mapf/markers and /tf) against the run's own states.

``check_recorded_views(bag, params)`` decodes the MCAP file of a bag directory with mcap-ros2-support (the
decoder Foxglove's ROS 2 support uses, reading the message definitions stored in the bag) and checks,
over the whole episode:

- the robots of the marker arrays stand, in order, on the cells of the recorded states;
- every recorded joint action was drawn: an array with each robot's next cell where the action sends it;
- every recorded plan was drawn: an array with each robot's planned path through the plan's cells;
- every state's mocap TF (``map`` -> ``<robot>/base_link``), in the ``settle_time`` before the state,
  lies within grid_state's ``settle_dist`` (plus the mocap noise) of the state's cell centre.

Cell centres are computed here from the params file (origin + (x + 0.5, y + 0.5) * cell_size), not by the
package. Returns counts of what was checked, so a caller can insist that there was something to check.
"""

from __future__ import annotations

import json
from pathlib import Path

import yaml

ADD = 0
DELTAS = {0: (0, 0), 1: (0, 1), 2: (0, -1), 3: (-1, 0), 4: (1, 0)}


def _decode(bag: Path, topics: list[str]) -> dict[str, list]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (path,) = Path(bag).glob("*.mcap")
    out: dict[str, list] = {t: [] for t in topics}
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, message, msg in reader.iter_decoded_messages(topics=topics, log_time_order=True):
            out[channel.topic].append((message.log_time, msg))
    return out


def _dedup(seq: list) -> list:
    return [x for i, x in enumerate(seq) if i == 0 or x != seq[i - 1]]


def check_recorded_views(bag: Path, params: Path) -> dict[str, int]:
    doc = yaml.safe_load(Path(params).read_text())
    fleet = doc["/**"]["ros__parameters"]
    size, (ox, oy), robots = fleet["cell_size"], fleet["map_origin"], fleet["robots"]
    settle = doc["/**/grid_state"]["ros__parameters"]
    noise = doc["/**/mocap"]["ros__parameters"]["noise_std"]

    def centre(cell) -> tuple[float, float]:
        return (round(ox + (cell[0] + 0.5) * size, 6), round(oy + (cell[1] + 0.5) * size, 6))

    got = _decode(bag, ["/mapf/state", "/mapf/joint_action", "/mapf/plan", "/mapf/markers", "/tf"])
    states = [json.loads(m.data) for _, m in got["/mapf/state"]]
    assert states, f"{bag}: no mapf/state recorded"
    arrays = [{(mk.ns, mk.id): mk for mk in m.markers} for _, m in got["/mapf/markers"]]
    assert arrays, f"{bag}: no mapf/markers recorded"

    def drawn(array, ns) -> list:
        return [array.get((ns, i)) for i in range(len(robots))]

    def robot_cells(array) -> tuple:
        return tuple(centre_of(m) for m in drawn(array, "robots"))

    def centre_of(marker) -> tuple[float, float]:
        return (round(marker.pose.position.x, 6), round(marker.pose.position.y, 6))

    # The robots' markers follow the states, step by step.
    expected = _dedup([tuple(centre(c) for c in s["positions"]) for s in states])
    assert _dedup([robot_cells(a) for a in arrays]) == expected, "robot markers do not follow the states"

    # Each joint action and each plan appears in some array, drawn on the right cells.
    states_by_step = {(s["episode"], s["step"]): s for s in states}
    actions = [json.loads(m.data) for _, m in got["/mapf/joint_action"]]
    for action in actions:
        state = states_by_step[(action["episode"], action["step"])]
        want = tuple(centre((x + DELTAS[a][0], y + DELTAS[a][1]))
                     for (x, y), a in zip(state["positions"], action["actions"]))
        assert any(all(m is not None and m.action == ADD for m in drawn(a, "next_cells"))
                   and tuple(centre_of(m) for m in drawn(a, "next_cells")) == want for a in arrays), \
            f"the joint action of step {action['step']} was not drawn"
    plans = [json.loads(m.data) for _, m in got["/mapf/plan"]]
    for plan in plans:
        want = [[centre(c) for c in p] if len(p) > 1 else None for p in plan["paths"]]
        assert any([[(round(q.x, 6), round(q.y, 6)) for q in m.points] if m.action == ADD else None
                    for m in drawn(a, "paths")] == want for a in arrays), \
            f"the plan of step {plan['step']} was not drawn"

    # Mocap TF of every robot just before each state: on the state's cells, as grid_state saw them settle.
    tol = settle["settle_dist"] + 6 * noise
    tf = [(t.header.stamp.sec + t.header.stamp.nanosec * 1e-9, t) for _, m in got["/tf"] for t in m.transforms]
    checked = 0
    for state in states:
        for name, cell in zip(robots, state["positions"]):
            x, y = centre(cell)
            near = [t for s, t in tf if t.child_frame_id == f"{name}/base_link"
                    and state["stamp"] - settle["settle_time"] <= s <= state["stamp"]]
            for t in near:
                assert t.header.frame_id == "map"
                d = ((t.transform.translation.x - x) ** 2 + (t.transform.translation.y - y) ** 2) ** 0.5
                assert d <= tol, f"step {state['step']}: TF of {name} {d:.3f} m from its cell (tolerance {tol} m)"
            checked += len(near)
    assert checked, f"{bag}: no mocap TF in the settle windows of the states"
    return {"states": len(states), "arrays": len(arrays), "actions": len(actions), "plans": len(plans),
            "tf_checked": checked}
