"""kdm_sweep: passivity and stability maps of force-controlled kinematically
defective manipulators (Zemiti et al., IEEE TCST 18(2), 2010).

Importing the package changes no process state: :func:`configure` sets up JAX
(float64, host devices, the XLA:CPU work-around, the compilation cache), and the
entry points call it. The public names below are imported on first use, so that
reading a result file or ``kdm-sweep --help`` does not import JAX.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_EXPORTS = {
    "configure": "runtime",
    "RuntimeConfigError": "runtime",
    "ConfigError": "io.config",
    "SweepConfig": "io.config",
    "load_sweep": "io.config",
    "parse_sweep": "io.config",
    "Result": "io.result",
    "Variable": "io.result",
    "run_sweep": "engine.sweep",
    "run": "api",
    "open": "api",
    "render_atlas": "atlas",
    "Controller": "controllers",
    "Robot": "robots",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'kdm_sweep' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
