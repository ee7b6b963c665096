"""shadowpair's Python API: two photos in, the soft shadow of the linear light between the
camera centres out.

    from pipeline import synthesize

    result = synthesize("a.png", "b.png")   # paths or BGR arrays; points=..., config=...
    result.visibility, result.shadowed, result.report
    result.save("out")

Everything here is imported on first use, so that ``import pipeline.config`` (the CLI's
first step) stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["synthesize", "run_and_save", "ShadowResult", "Report", "DetectionFailed", "InputError", "Config",
           "resolve_config"]

_HOME = {
    "synthesize": ("pipeline.api", "synthesize"),
    "run_and_save": ("pipeline.api", "run_and_save"),
    "ShadowResult": ("pipeline.api", "ShadowResult"),
    "Report": ("pipeline.api", "Report"),
    "DetectionFailed": ("pipeline.api", "DetectionFailed"),
    "InputError": ("pipeline.points_io", "InputError"),
    "Config": ("pipeline.config", "Config"),
    "resolve_config": ("pipeline.config", "resolve"),
}


def __getattr__(name: str) -> Any:
    if name not in _HOME:
        raise AttributeError(f"module 'pipeline' has no attribute {name!r}")
    module, attr = _HOME[name]
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
