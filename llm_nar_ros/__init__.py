"""llm_nar_ros: multi-agent path finding for a fleet of mecanum robots with LLM-NAR (ROS 2 Jazzy)."""

__version__ = "0.1.0"
