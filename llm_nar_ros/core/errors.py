"""Exception family of the core: every message names the file, line, field or agent at fault."""


class LlmNarError(Exception):
    """Base class of every error this package raises on purpose."""


class MapError(LlmNarError, ValueError):
    """A malformed map, scenario or instance (unknown symbol, cell off the map, unreachable goal, ...)."""


class ConfigError(LlmNarError, ValueError):
    """A bad parameter or configuration value."""


class PlanError(LlmNarError, RuntimeError):
    """A planner was asked for something it cannot do (for example, a plan that was never found)."""
