"""tf2_msgs/msg/TFMessage where it can be used, or the reason it cannot.

The ros-jazzy-* wheels on PyPI ship no tf2_msgs; ``make build`` builds one from vendor/tf2_msgs (the
upstream message definition, so the same type hash) unless a ROS 2 install provides it. Importing the
Python class is not enough: its type support libraries are found through LD_LIBRARY_PATH
(``source scripts/env.sh`` or the install space's setup.bash puts them there), and without them the first
publisher would fail. fleet_view and bag_record ask here once, at start-up, and go on without /tf.
"""

from __future__ import annotations

from typing import Optional


def load_tf_message() -> tuple[Optional[type], str]:
    """(TFMessage, "") when /tf can be published and subscribed here, else (None, why not)."""
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError:
        return None, ("tf2_msgs is not installed (the PyPI wheels have none: `make build` builds "
                      "vendor/tf2_msgs; a ROS 2 install has ros-jazzy-tf2-msgs)")
    from rclpy.type_support import check_for_type_support

    try:
        check_for_type_support(TFMessage)
    except Exception as exc:  # noqa: BLE001 - rosidl raises its own UnsupportedTypeSupport and ImportErrors
        return None, (f"tf2_msgs is installed but its type support does not load ({exc}): is its lib/ on "
                      "LD_LIBRARY_PATH (source scripts/env.sh)?")
    return TFMessage, ""
