"""Run configuration: named frozen presets, strict overrides, and a TOML round trip.

A config is a tree of frozen dataclasses. Presets are selected by name, then
overridden from a TOML file and from ``--set section.key=value``. An unknown key or
a bad value is an error that names the valid choices; nothing is silently dropped.
Every run writes its resolved config as TOML, and that file reproduces the run.
"""

from __future__ import annotations

import dataclasses
import tomllib
import typing
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

__all__ = [
    "ConfigError",
    "ShadowConfig",
    "RefineConfig",
    "DetectConfig",
    "Config",
    "PRESETS",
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
        _choice("shadow.method", self.method, METHODS)
        _in_range("shadow.stability_draws", self.stability_draws, 0, 1000)
        _in_range("shadow.lights", self.lights, 1, 100_000)
        _in_range("shadow.strength", self.strength, 0.0, 1.0)
        _in_range("shadow.height_ratio", self.height_ratio, 0.0, 1e6)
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
        _in_range("refine.sigma_px", self.sigma_px, 1e-3, 100.0)
        _in_range("refine.max_iter", self.max_iter, 1, 10_000)
        _choice("refine.loss", self.loss, LOSSES)


FEATURES = ("opencv_sift", "opencv_orb", "kornia_dog", "kornia_harris", "skimage_orb", "skimage_sift")


@dataclass(frozen=True)
class DetectConfig:
    """Automatic detection (``shadowpair run`` without ``--points``).

    Attributes:
        features: keypoint backend (``detectors.registry.FEATURE_BACKENDS``).
        max_keypoints: keypoints per image at most.
        contrast_threshold: SIFT-style contrast threshold (lower finds more on plain floors).
            0.01, not OpenCV's 0.04: Middlebury's concrete floor needs it to give a plane,
            and the bundled scenes score the same (BENCHMARKS.md §7b, §7d).
        max_side: images whose longer side exceeds this are downscaled for detection
            (the shadow is still computed at full size); 0 never downscales.
        markers: use ArUco/AprilTag markers when present.
        min_plane_inliers: a plane needs at least this many matches; a plane of two or more
            markers seen in both views needs none (its corners fix it), one of a single marker does.
        max_planes: planes at most, marker planes included (those of the most markers first).
        epipole_min_inliers: off-plane descriptor matches that must agree on the epipole when
            it comes from them (the last resort; the face corners' epipole needs four
            agreeing corners, and a second plane's homology none).
        polygon_tol_px: silhouette polygons fit the mask boundary to this (detection pixels).
        base_px: a matched vertex with less plane parallax than this is a base point.
        grabcut_scale: the object step's graph cut runs on images resized by this, in
            (0, 1], and the outline is then recut at full resolution in a band. 0.5 makes
            the object step 2-3x faster for about 0.01 less mask IoU, but the face
            corners are sensitive to it (BENCHMARKS.md §7b), so every preset keeps 1.
        grabcut_model_scale: at ``grabcut_scale`` 1, the cut's colour models are learned
            on the whole images resized by this, in (0, 1], and the cut itself runs at
            full resolution in the objects' window (BENCHMARKS.md §7e).
        bg_margin_px: plane-confirmed pixels within this of an object's seeds are left to
            the graph cut instead of being certain background (an object's foot has too
            little parallax for the warp to tell it from the plane).
        layer_outline_px: an object found as a layer (a solid of no flat faces) is modelled
            by its outline simplified to this (detection px): fewer vertices are faster,
            more follow the silhouette (BENCHMARKS.md §7d charts the trade).
        foot_band_px: each object's outline is recut by colour alone within this of it
            (detection px), so that its foot reaches the contact with the plane, which
            the warp cannot tell from the plane; 0 keeps the graph cut's outline.
        corner_snap_px: a face corner within this of a silhouette polygon vertex takes
            the vertex's place (detection px); 0 leaves the face corners where they are.
            BENCHMARKS.md §7b has the sweep behind both defaults.
    """

    features: str = "opencv_sift"
    max_keypoints: int = 4000
    contrast_threshold: float = 0.01
    max_side: int = 1600
    markers: bool = True
    min_plane_inliers: int = 30
    max_planes: int = 3
    epipole_min_inliers: int = 8
    polygon_tol_px: float = 1.5
    base_px: float = 2.0
    grabcut_scale: float = 1.0
    grabcut_model_scale: float = 0.35
    bg_margin_px: int = 0
    layer_outline_px: float = 3.0
    foot_band_px: int = 4
    corner_snap_px: float = 5.0

    def __post_init__(self) -> None:
        _choice("detect.features", self.features, FEATURES)
        _in_range("detect.max_keypoints", self.max_keypoints, 50, 100_000)
        _in_range("detect.contrast_threshold", self.contrast_threshold, 1e-4, 0.5)
        if self.max_side != 0:
            _in_range("detect.max_side", self.max_side, 64, 100_000)
        _in_range("detect.min_plane_inliers", self.min_plane_inliers, 4, 100_000)
        _in_range("detect.max_planes", self.max_planes, 1, 8)
        _in_range("detect.epipole_min_inliers", self.epipole_min_inliers, 2, 10_000)
        _in_range("detect.polygon_tol_px", self.polygon_tol_px, 0.1, 20.0)
        _in_range("detect.base_px", self.base_px, 0.1, 50.0)
        _in_range("detect.grabcut_scale", self.grabcut_scale, 0.1, 1.0)
        _in_range("detect.grabcut_model_scale", self.grabcut_model_scale, 0.1, 1.0)
        _in_range("detect.bg_margin_px", self.bg_margin_px, 0, 100)
        _in_range("detect.layer_outline_px", self.layer_outline_px, 0.5, 50.0)
        _in_range("detect.foot_band_px", self.foot_band_px, 0, 50)
        _in_range("detect.corner_snap_px", self.corner_snap_px, 0.0, 20.0)


@dataclass(frozen=True)
class Config:
    """The whole run configuration."""

    preset: str = "balanced"
    shadow: ShadowConfig = field(default_factory=ShadowConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    detect: DetectConfig = field(default_factory=DetectConfig)


def _choice(key: str, value: Any, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ConfigError(f"{key} = {value!r} is not valid: expected one of {', '.join(choices)}")


def _in_range(key: str, value: float, lo: float, hi: float) -> None:
    if not lo <= value <= hi:
        raise ConfigError(f"{key} = {value!r} is out of range: expected {lo} to {hi}")


PRESETS: dict[str, Config] = {
    # Exact visibility is both the fastest and the exact choice (BENCHMARKS.md §4), so
    # every preset uses it. "fast" skips the refinement (about 17 ms per pair on the
    # bundled scenes, at the cost of the accuracy it buys on noisy points, §6) and
    # detects on images of at most 1000 px, with the same 4000 keypoints (with 2000 the
    # ground of room_corner loses its plane and the shadow goes wrong, §4b; the object step's graph cut
    # at half resolution would save another 1-2 s per pair, but box_markers A falls
    # 0.96 -> 0.88 IoU and hard B 0.94 -> 0.80, §7b, so it stays at full resolution);
    # "accurate" allows 200
    # refinement iterations and detects at up to 2400 px, with the same 4000 keypoints: with
    # 6000 or 8000 the bundled 640x480 scenes gain nothing overall and slab misses its targets (B: IoU
    # 0.874, MAE 0.108; BENCHMARKS.md §7e, session 12). The stability check (§8) costs 0.1-0.2 s
    # per run; "fast" redraws 4 times instead of 8.
    "fast": Config(preset="fast", refine=RefineConfig(enabled=False), shadow=ShadowConfig(stability_draws=4),
                   detect=DetectConfig(max_side=1000)),
    "balanced": Config(preset="balanced"),
    "accurate": Config(preset="accurate", refine=RefineConfig(max_iter=200),
                       detect=DetectConfig(max_side=2400)),
}


def preset(name: str) -> Config:
    """The named preset."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset '{name}': expected one of {', '.join(PRESETS)}")
    return PRESETS[name]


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
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc)) from None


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


def to_toml(config: Any) -> str:
    """The config as TOML that :func:`resolve` reads back to an equal config."""
    data = to_dict(config)
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for section, table in data.items():
        if isinstance(table, dict):
            lines += ["", f"[{section}]"] + [f"{k} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"
