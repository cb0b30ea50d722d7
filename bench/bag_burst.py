"""Burst into bag_record: N small std_msgs/String at a fixed wall-clock rate from this process, then count.

    source scripts/env.sh && python bench/bag_burst.py [--count 10000] [--rate 2000] [--storage mcap]

Starts the installed bag_record (`ros2 run`) on mapf/events, waits until it records (warm-up messages,
not counted), publishes
"burst <i>" messages paced by the monotonic clock (a tight loop that sleeps until each one is due), waits
until the recorder has acknowledged all of them, stops it with SIGINT and counts what the bag holds.
Prints "sent N, recorded M, lost K" and the achieved rate; exits 1 if any message was lost or reordered.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=10_000)
    ap.add_argument("--rate", type=float, default=2000.0, help="messages per second (wall clock)")
    ap.add_argument("--depth", type=int, default=1000, help="publisher history depth (reliable, keep last)")
    ap.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3"))
    ap.add_argument("--out", help="bag directory to create (default: a temporary one)")
    args = ap.parse_args()

    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from llm_nar_ros.bags.reader import BagReader

    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bag_burst_")) / "bag"
    log = out.parent / f"{out.name}.record.log"
    out.parent.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("ROS_LOG_DIR", str(out.parent / "ros"))
    rec = subprocess.Popen([str(ROOT / "scripts/bin/ros2"), "run", "llm_nar_ros", "bag_record", "--ros-args",
                            "-p", f"output:={out}", "-p", f"storage:={args.storage}", "-p", "topics:=[mapf/events]"],
                           stdout=log.open("w"), stderr=subprocess.STDOUT, start_new_session=True)
    rclpy.init()
    node = rclpy.create_node("bag_burst")
    pub = node.create_publisher(String, "mapf/events", QoSProfile(
        depth=args.depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE))
    try:
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() == 0:
            if rec.poll() is not None or time.monotonic() > deadline:
                print(f"bag_record did not subscribe (exit {rec.poll()}); see {log}", file=sys.stderr)
                return 1
            time.sleep(0.01)
        # A matched count is not enough (the recorder's reader may match our writer a moment later and
        # miss what came first): send warm-ups until the recorder logs its first message.
        while "first message on /mapf/events" not in log.read_text():
            if rec.poll() is not None or time.monotonic() > deadline:
                print(f"bag_record recorded nothing (exit {rec.poll()}); see {log}", file=sys.stderr)
                return 1
            pub.publish(String(data="warm-up"))
            time.sleep(0.02)
        msg = String()
        period = 1.0 / args.rate
        t0 = time.monotonic()
        for i in range(args.count):
            due = t0 + i * period
            left = due - time.monotonic()
            if left > 0:
                time.sleep(left)
            msg.data = f"burst {i}"
            pub.publish(msg)
        elapsed = time.monotonic() - t0
        acked = pub.wait_for_all_acked(Duration(seconds=30))
    finally:
        if rec.poll() is None:
            rec.send_signal(signal.SIGINT)
        try:
            rec.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(rec.pid, signal.SIGKILL)
            rec.wait()
        node.destroy_node()
        rclpy.try_shutdown()
    with BagReader(out) as bag:
        got = [bag.deserialize(raw, "std_msgs/msg/String").data for *_, raw in bag.messages()]
    got = [text for text in got if text != "warm-up"]
    in_order = got == [f"burst {i}" for i in range(len(got))]
    lost = args.count - len(got)
    print(f"sent {args.count}, recorded {len(got)}, lost {lost}")
    print(f"achieved rate {args.count / elapsed:.0f} Hz (target {args.rate:.0f} Hz, {elapsed:.2f} s); "
          f"all acked: {acked}; in order: {in_order}; recorder exit {rec.returncode}; bag {out}")
    return 0 if lost == 0 and in_order and rec.returncode == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
