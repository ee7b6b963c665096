"""Run configuration: named frozen presets, strict overrides, and a TOML round trip.

A config is a tree of frozen dataclasses. The automatic run's detector options are
nested in it as the detectors define them (:mod:`detectors.options`), so their defaults
live in one place and each step passes its group straight to its detector. Presets
are overrides on the default tree, selected by name, then overridden from a TOML
file and from ``--set section.key=value`` (``--set detect.features.max_keypoints=3000``).
An unknown key or a bad value is an error that names the valid choices; nothing is
silently dropped. Every run writes its resolved config as TOML, and that file
reproduces the run.
"""

from __future__ import annotations

import dataclasses
import tomllib
import typing
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from detectors.checks import Domain, OptionError, check, integer, number, one_of
from detectors.epipole import ParallaxOptions
from detectors.options import (
    DenseParallaxOptions,
    EpipoleOptions,
    FaceOptions,
    FeatureOptions,
    MultiPlaneOptions,
    RegionOptions,
)

__all__ = [
    "ConfigError",
    "ShadowConfig",
    "RefineConfig",
    "DetectConfig",
    "Config",
    "PRESETS",
    "PRESET_OVERRIDES",
    "preset",
    "apply_overrides",
    "parse_assignments",
    "load_toml",
    "to_toml",
    "to_dict",
    "resolve",
]


class ConfigError(ValueError):
    """A bad preset name, key or value; the message lists what is valid."""


METHODS = ("closed-form", "paper")


@dataclass(frozen=True)
class ShadowConfig:
    """How the linear light's shadow is computed and drawn.

    Attributes:
        method: ``closed-form`` (homography of all plane points and closed-form
            trajectories) or ``paper`` (five-point cross ratios and edge propagation).
        exact: exact visibility of the whole light (closed-form only); otherwise
            ``lights`` sampled point lights.
        lights: number of point lights when sampling.
        strength: how dark full shadow is: pixels become ``1 - strength (1 - v)``.
        light_range: ``(mu0, mu1)``, the light as a part of the baseline from C_A (0)
            to C_B (1); values outside [0, 1] extend it along the line.
        height_ratio: ``h_B / h_A``, the cameras' heights above the base plane; 0
            means "from the cameras' intrinsics when given, else 1".
        stability_draws: bootstrap draws of the geometry under the points' own
            noise (``shadow.uncertainty``) that warn when the shadow is unstable;
            0 skips the check.
    """

    method: str = "closed-form"
    exact: bool = True
    lights: int = 30
    strength: float = 0.6
    light_range: tuple[float, float] = (0.0, 1.0)
    height_ratio: float = 0.0
    stability_draws: int = 8

    def __post_init__(self) -> None:
        check(self, method=one_of(METHODS), stability_draws=integer(0, 1000), lights=integer(1, 100_000),
              strength=number(0.0, 1.0), height_ratio=number(0.0, 1e6))
        lo, hi = self.light_range
        if not (-1e3 <= lo <= 1e3 and -1e3 <= hi <= 1e3 and hi >= lo):
            raise ConfigError(f"shadow.light_range must be two numbers mu0 <= mu1, got {list(self.light_range)}")
        if self.method == "paper" and self.exact:
            raise ConfigError("shadow.exact needs shadow.method = 'closed-form': the paper's method samples lights")


LOSSES = ("huber", "cauchy", "l2")


@dataclass(frozen=True)
class RefineConfig:
    """The differentiable refinement of all correspondences onto one two-view model.

    Attributes:
        enabled: refine before the shadow is computed.
        sigma_px: the detection noise the point displacements are measured in.
        max_iter: Levenberg-Marquardt iterations at most.
        loss: robust loss on the displacements.
    """

    enabled: bool = True
    sigma_px: float = 1.0
    max_iter: int = 50
    loss: str = "huber"

    def __post_init__(self) -> None:
        check(self, sigma_px=number(1e-3, 100.0), max_iter=integer(1, 10_000), loss=one_of(LOSSES))


FEATURES = ("opencv_sift", "opencv_orb", "kornia_dog", "kornia_harris", "skimage_orb", "skimage_sift")
_SIDE, _NEVER = integer(64, 100_000), integer(0, 0)
MAX_SIDE = Domain(lambda v: _NEVER.accepts(v) or _SIDE.accepts(v), f"0 (never downscale) or {_SIDE.expected}")


@dataclass(frozen=True)
class DetectConfig:
    """Automatic detection (``shadowpair run`` without ``--points``).

    The fields are the run's own; the groups are the detectors' options
    (:mod:`detectors.options`), whose defaults are the run's.

    Attributes:
        feature_backend: keypoint backend (``detectors.registry.FEATURE_BACKENDS``).
        max_side: images whose longer side exceeds this are downscaled for detection
            (the shadow is still computed at full size); 0 never downscales.
        markers: use ArUco/AprilTag markers when present.
        polygon_tol_px: silhouette polygons fit the mask boundary to this (detection
            pixels); the faces' outlines have their own, ``faces.polygon_tol_px``.
        base_px: a silhouette vertex or face corner with less plane parallax than this
            is a base point (detection pixels); ``faces.base_px`` is the face pairing's own.
        layer_outline_px: an object found as a layer (a solid of no flat faces) is modelled
            by its outline simplified to this (detection px): fewer vertices are faster,
            more follow the silhouette (BENCHMARKS.md §7d charts the trade).
        foot_band_px: each object's outline is recut by colour alone within this of it
            (detection px), so that its foot reaches the contact with the plane, which
            the warp cannot tell from the plane; 0 keeps the graph cut's outline.
        corner_snap_px: a face corner within this of a silhouette polygon vertex takes
            the vertex's place (detection px); 0 leaves the face corners where they are.
            BENCHMARKS.md §7b has the sweep behind both defaults.
        features: keypoint detection, for the planes and for the off-plane epipole.
        planes: the planes. ``max_planes`` counts the marker planes too (those of the
            most markers first); a plane needs ``homography.min_inliers`` matches, except
            a plane of two or more markers seen in both views (its corners fix it).
        regions: the plane regions and the objects' silhouettes (the graph cut).
        faces: the objects' flat faces, their corners' pairings and epipole.
        epipole: the epipole from off-plane descriptor matches, the last resort; its
            ``min_inliers`` matches must agree (the face corners' epipole needs
            ``faces.min_support`` corners, a second plane's homology none).
        parallax: the epipole from the plane parallax of all the planes' matches, ghosts of
            repeated texture left out (``detectors.epipole``): the source after all the
            others, and an independent check of theirs in the report.
        dense: the dense plane parallax of each view after the geometry is solved
            (``pipeline.dense``): pixels off the base plane do not receive its shadow, and
            those no model covers cast one as a sheet.
    """

    feature_backend: str = "opencv_sift"
    max_side: int = 1600
    markers: bool = True
    polygon_tol_px: float = 1.5
    base_px: float = 2.0
    layer_outline_px: float = 3.0
    foot_band_px: int = 4
    corner_snap_px: float = 5.0
    features: FeatureOptions = field(default_factory=FeatureOptions)
    planes: MultiPlaneOptions = field(default_factory=MultiPlaneOptions)
    regions: RegionOptions = field(default_factory=RegionOptions)
    faces: FaceOptions = field(default_factory=FaceOptions)
    epipole: EpipoleOptions = field(default_factory=EpipoleOptions)
    parallax: ParallaxOptions = field(default_factory=ParallaxOptions)
    dense: DenseParallaxOptions = field(default_factory=DenseParallaxOptions)

    def __post_init__(self) -> None:
        check(self, feature_backend=one_of(FEATURES), max_side=MAX_SIDE, polygon_tol_px=number(0.1, 20.0),
              base_px=number(0.1, 50.0), layer_outline_px=number(0.5, 50.0), foot_band_px=integer(0, 50),
              corner_snap_px=number(0.0, 20.0))


@dataclass(frozen=True)
class Config:
    """The whole run configuration."""

    preset: str = "balanced"
    shadow: ShadowConfig = field(default_factory=ShadowConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    detect: DetectConfig = field(default_factory=DetectConfig)


def _field_types(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in fields(cls)}


def _number(key: str, value: Any, kind: type, noun: str) -> int | float:
    """An int (or, for ``kind=float``, an int or float) from a TOML value or a string."""
    if isinstance(value, str):
        try:
            value = kind(value)
        except ValueError:
            raise ConfigError(f"{key} expects {noun}, got {value!r}") from None
    allowed = (int,) if kind is int else (int, float)
    if isinstance(value, bool) or not isinstance(value, allowed):
        raise ConfigError(f"{key} expects {noun}, got {value!r}")
    return value


def _coerce(key: str, value: Any, typ: Any) -> Any:
    """Check (and gently convert) a TOML or command-line value against a field type."""
    origin = typing.get_origin(typ)
    if typ is bool:
        if isinstance(value, str) and value.lower() in ("true", "false"):
            return value.lower() == "true"
        if not isinstance(value, bool):
            raise ConfigError(f"{key} expects true or false, got {value!r}")
        return value
    if typ is int:
        return _number(key, value, int, "an integer")
    if typ is float:
        value = _number(key, value, float, "a number")
        if value != value or value in (float("inf"), float("-inf")):
            raise ConfigError(f"{key} expects a finite number, got {value!r}")
        return float(value)
    if typ is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} expects a string, got {value!r}")
        return value
    if origin is tuple:
        if isinstance(value, str):
            value = [v for v in value.replace(":", ",").split(",") if v.strip()]
        args = typing.get_args(typ)
        if not isinstance(value, (list, tuple)) or len(value) != len(args):
            raise ConfigError(f"{key} expects {len(args)} values, got {value!r}")
        return tuple(_coerce(key, v, a) for v, a in zip(value, args))
    raise ConfigError(f"{key}: unsupported field type {typ}")


def _bad_value(key: str, exc: OptionError) -> ConfigError:
    """The one-line error of a value outside its field's domain, named by its full key."""
    problem = "is not valid" if exc.domain.kind == "choice" else "is out of range"
    return ConfigError(f"{key} = {exc.value!r} {problem}: expected {exc.domain.expected}")


def apply_overrides(config: Any, overrides: dict[str, Any], prefix: str = "") -> Any:
    """A copy of ``config`` with nested ``overrides`` applied; unknown keys are errors."""
    types_ = _field_types(type(config))
    changes = {}
    for key, value in overrides.items():
        full = f"{prefix}{key}"
        if key not in types_:
            valid = ", ".join(f"{prefix}{k}" for k in types_)
            raise ConfigError(f"unknown config key '{full}': expected one of {valid}")
        current = getattr(config, key)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise ConfigError(f"'{full}' is a section: expected a table of keys, got {value!r}")
            changes[key] = apply_overrides(current, value, f"{full}.")
        else:
            changes[key] = _coerce(full, value, types_[key])
    try:
        return replace(config, **changes)
    except ConfigError:
        raise
    except OptionError as exc:
        raise _bad_value(f"{prefix}{exc.name}", exc) from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{prefix.rstrip('.') or 'config'}: {exc}") from None


# Exact visibility is both the fastest and the exact choice (BENCHMARKS.md §4), so every
# preset uses it. "fast" skips the refinement (and the accuracy it buys on noisy points,
# §6; room_corner then misses its target, §7e), redraws the stability check 4 times
# instead of 8, and detects on images of at most 1000 px; "accurate" allows 200
# refinement iterations and detects at up to 2400 px. Every preset keeps 4000 keypoints:
# with 3000 room_corner loses its ground plane (§7e), and with 6000 or 8000 slab misses
# its targets. Every preset keeps the object step's graph cut at full resolution: at half
# resolution it is no faster and slab misses its targets (§7e).
PRESET_OVERRIDES: dict[str, dict[str, Any]] = {
    "fast": {"refine": {"enabled": False}, "shadow": {"stability_draws": 4}, "detect": {"max_side": 1000}},
    "balanced": {},
    "accurate": {"refine": {"max_iter": 200}, "detect": {"max_side": 2400}},
}
PRESETS: dict[str, Config] = {name: apply_overrides(Config(preset=name), overrides)
                              for name, overrides in PRESET_OVERRIDES.items()}


def preset(name: str) -> Config:
    """The named preset."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset '{name}': expected one of {', '.join(PRESETS)}")
    return PRESETS[name]


def parse_assignments(items: list[str]) -> dict[str, Any]:
    """``["shadow.lights=64", ...]`` -> nested dict of strings (coerced by :func:`apply_overrides`)."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set expects key=value, got {item!r}")
        key, value = item.split("=", 1)
        node = out
        parts = key.strip().split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set {key}: '{part}' is set twice as a value and a section")
        node[parts[-1]] = value.strip()
    return out


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML override file; a bad file is a one-line :class:`ConfigError`."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file '{path}' not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file '{path}' is not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"cannot read config file '{path}': {exc.strerror}") from None


def resolve(preset_name: str | None = None, toml_path: str | Path | None = None, assignments: list[str] = ()) -> Config:
    """Preset, then TOML file, then ``--set`` assignments.

    The preset is ``preset_name`` when given, else the file's ``preset`` key, else
    ``balanced``; a resolved config written by a run therefore reproduces it.
    """
    overrides = load_toml(toml_path) if toml_path is not None else {}
    file_preset = overrides.pop("preset", None)
    config = preset(preset_name or (str(file_preset) if file_preset is not None else "balanced"))
    if overrides:
        config = apply_overrides(config, overrides)
    if assignments:
        config = apply_overrides(config, parse_assignments(list(assignments)))
    return config


def to_dict(config: Any) -> dict[str, Any]:
    """Nested plain dict (tuples as lists) of a config tree."""
    out = {}
    for f in fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = to_dict(value)
        elif isinstance(value, tuple):
            out[f.name] = list(value)
        else:
            out[f.name] = value
    return out


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def _toml_table(table: dict[str, Any], path: str = "") -> list[str]:
    """The lines of one table: its ``[path]`` header and values, then each of its subtables."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in table.items() if not isinstance(v, dict)]
    if path:
        lines = ["", f"[{path}]"] + lines
    for key, value in table.items():
        if isinstance(value, dict):
            lines += _toml_table(value, f"{path}.{key}" if path else key)
    return lines


def to_toml(config: Any) -> str:
    """The config as TOML that :func:`resolve` reads back to an equal config."""
    return "\n".join(_toml_table(to_dict(config))) + "\n"
