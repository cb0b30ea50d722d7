"""The QoS profiles of the graph's topics, one definition for the nodes (``nodes/common.py`` gives them on) and
for the processes that talk to a running graph from outside it (``eval/faults.py``'s injector)."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

SENSOR_QOS = qos_profile_sensor_data  # poses: best effort, keep last 5
RELIABLE_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
# cmd_vel: reliable, only the newest command kept. A robot (or the simulator) that falls behind must act on
# the dispatcher's latest command, a stop included, never work through a queue of old ones: with depth 50 a
# starved simulator replayed up to a second of stale drive commands after the dispatcher had stopped.
COMMAND_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
# Latched (transient local, depth 1) for mapf/state and mapf/joint_action: a late-joining subscriber still
# gets the current step, and the episode/step check in every receiver drops a replayed old one.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
# mapf/events: reliable, transient local, the last 50 of each writer kept. Events are a log, like /rosout
# (transient local too): a reader that matches a writer late still gets what it said meanwhile. A restarted
# node speaks at once ("goes on at step k from its journal") while discovery may pair it with one reader a
# moment after another; with a volatile writer the late reader had lost those events for good. A volatile
# reader (the dispatcher, ros2 topic echo by default) is compatible and gets only what comes after it.
EVENTS_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
