"""The compiled core (``_lns_native``, C++ through pybind11, built by setup.py), or None where it is not built.

One place that tries the import, so the modules that use it (core/lns.py, core/grid.py) need not import each
other: each has a pure-Python path giving the same results.
"""

try:
    from . import _lns_native as NATIVE
except ImportError:  # pragma: no cover - depends on the build
    NATIVE = None


def wanted(native) -> bool:
    """Whether to run the compiled core: ``native`` None runs it when it is built, True requires it (an error
    when it is not built), False never runs it."""
    if native and NATIVE is None:
        raise RuntimeError("the compiled core (llm_nar_ros.core._lns_native) is not built")
    return NATIVE is not None if native is None else bool(native)
