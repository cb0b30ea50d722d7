"""Where a setting's default is read from its one definition: a dataclass field or a function's keyword.

The ``llm-nar`` options and the nodes' parameters that set a library value take their defaults through
``default_of``, so the value is written once, beside the code that uses it.
"""

from __future__ import annotations

import dataclasses
import inspect


def default_of(owner, name: str):
    """The default of field ``name`` of a dataclass, or of keyword ``name`` of a function: what an option
    that sets it defaults to (its help can print it with ``%(default)s``)."""
    if dataclasses.is_dataclass(owner):
        f = {f.name: f for f in dataclasses.fields(owner)}[name]
        if f.default is not dataclasses.MISSING:
            return f.default
        if f.default_factory is not dataclasses.MISSING:
            return f.default_factory()
    else:
        default = inspect.signature(owner).parameters[name].default
        if default is not inspect.Parameter.empty:
            return default
    raise KeyError(f"{owner.__qualname__}.{name} has no default")
