"""Which nodes of the graph are alive, from their heartbeats (no ROS here).

Every node publishes a heartbeat on ``mapf/heartbeat`` ten times a wall-clock second from its own thread
(nodes/common.Heartbeat). A node is *lost* when no heartbeat came for ``lease_s`` seconds of the watcher's
monotonic clock (wall time, not the graph's clock: a dead simulator stops sim time, and losing it must still
be noticed), and *back* with its next heartbeat. A node whose heartbeat says it runs in the watcher's own
process space (same machine and pid namespace) is lost sooner: as soon as its process has exited, which the
watcher checks by pid on every ``check`` (a SIGKILLed node is seen in one watch period, not one lease; the
lease stays the signal for nodes on other machines and for hung processes). Late heartbeats of an exited
process are ignored, so only a new process brings the node back. Only the nodes named in ``required`` are watched
(a tool that comes and goes, like a probe or a recorder, must not pause the fleet). A required node never heard yet
is *missing*, not lost (a bring-up starts its nodes one after the other): ``missing()`` names them, and the
watcher waits for them before anything moves.

Why heartbeats and not DDS liveliness QoS: a heartbeat names its node and fleet in the message, is visible
to `ros2 topic echo` and recorded in bags, and works the same for every node and topic type; liveliness
events say only that *a* writer of a topic changed, and a killed process is only seen after its participant
lease (20 s by default in Fast DDS).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable, Optional


@dataclass
class NodeWatch:
    lease_s: float = 1.0
    required: tuple[str, ...] = ()
    started: float = 0.0
    last_beat: dict[str, float] = field(default_factory=dict)
    pids: dict[str, int] = field(default_factory=dict)
    lost: dict[str, float] = field(default_factory=dict)   # node -> when it was declared lost
    local: set[str] = field(default_factory=set)           # nodes whose last heartbeat came from our process space
    exited: set[tuple[str, int]] = field(default_factory=set)  # (node, pid) whose process was seen gone

    def beat(self, node: str, now: float, pid: int | None = None, local: bool = False) -> bool:
        """A heartbeat of ``node`` at ``now``; ``local``: its process runs in the watcher's process space.
        True when it restarted (another process id than before)."""
        if pid is not None and (node, pid) in self.exited:
            return False  # a sample still in flight from a process that has exited
        restarted = pid is not None and node in self.pids and self.pids[node] != pid
        self.last_beat[node] = now
        if pid is not None:
            self.pids[node] = pid
        if local and pid is not None:
            self.local.add(node)
        else:
            self.local.discard(node)
        return restarted

    def check(self, now: float, process_alive: Optional[Callable[[int], bool]] = None
              ) -> tuple[list[str], list[str]]:
        """(nodes lost since the last check, nodes back since the last check). ``process_alive(pid)`` (when
        given) is asked about every local node's process."""
        newly_lost, back = [], []
        for node in self.required:
            if node not in self.last_beat:
                continue
            seen = self.last_beat[node]
            pid = self.pids.get(node)
            if (process_alive is not None and node in self.local and pid is not None
                    and (node, pid) not in self.exited and not process_alive(pid)):
                self.exited.add((node, pid))
            gone = pid is not None and (node, pid) in self.exited
            if gone or now - seen > self.lease_s:
                if node not in self.lost:
                    self.lost[node] = now
                    newly_lost.append(node)
            elif node in self.lost:
                del self.lost[node]
                back.append(node)
        return newly_lost, back

    def why_lost(self, node: str, now: float) -> str:
        """Why ``node`` counts as lost, in words for an event."""
        pid = self.pids.get(node)
        if pid is not None and (node, pid) in self.exited:
            return f"its process (pid {pid}) has exited"
        return f"silent for {self.silent_for(node, now):.2f} s (node_lease_s {self.lease_s})"

    def missing(self) -> list[str]:
        """Required nodes never heard so far."""
        return [n for n in self.required if n not in self.last_beat]

    def silent_for(self, node: str, now: float) -> float:
        return now - self.last_beat.get(node, self.started)

    def lost_longest(self, now: float) -> float:
        """Seconds the longest-lost node has been lost (0.0 when none is)."""
        return max((now - t for t in self.lost.values()), default=0.0)

    @staticmethod
    def names(nodes: Iterable[str]) -> tuple[str, ...]:
        return tuple(sorted(n if n.startswith("/") else "/" + n for n in nodes))
