"""Exception family of the core: every message names the file, line, field or agent at fault."""

from __future__ import annotations


class LlmNarError(Exception):
    """Base class of every error this package raises on purpose."""


class MapError(LlmNarError, ValueError):
    """A malformed map, scenario or instance (unknown symbol, cell off the map, unreachable goal, ...).

    ``agent`` is the index of the agent at fault, where there is one.
    """

    def __init__(self, message: str, agent: int | None = None):
        super().__init__(message)
        self.agent = agent


class ConfigError(LlmNarError, ValueError):
    """A bad parameter or configuration value."""


class PlanError(LlmNarError, RuntimeError):
    """A planner was asked for something it cannot do (for example, a plan that was never found)."""


class BagError(LlmNarError, RuntimeError):
    """A missing, corrupt or unreadable rosbag2 directory, or an unknown topic or type in it."""
