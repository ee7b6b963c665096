"""The ``shadowpair`` command line.

Every failure the user can cause ends in one line on stderr and a non-zero exit:
``shadowpair: error: <what was wrong and what was expected>``. Warnings go to
stderr as ``shadowpair: warning: ...`` and into ``report.json``.
"""

from __future__ import annotations

import argparse
import os
import sys

from shadow.scene import GeometryError

from .config import PRESETS, Config, ConfigError, apply_overrides, resolve, to_toml
from .points_io import InputError

__all__ = ["main", "build_parser"]

EXIT_USER_ERROR = 2
EXIT_INTERNAL = 3
EXIT_DETECTION_FAILED = 4


class CliError(ValueError):
    """A usage error found after argument parsing."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, no usage dump
        raise CliError(f"{message} (see {self.prog} --help)")


def _add_config_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default=None, help=f"named preset: {', '.join(PRESETS)} (default balanced)")
    p.add_argument("--config", metavar="FILE", help="TOML file of overrides (a run's config.toml reproduces it)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], help="override one key, e.g. shadow.lights=64")


def _add_overwrite_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--overwrite", action="store_true",
                   help="replace the outputs of an earlier run in the output folder (never an input file)")


def _add_shadow_options(p: argparse.ArgumentParser) -> None:
    light = p.add_mutually_exclusive_group()
    light.add_argument("--lights", type=int, metavar="N", help="sample N point lights (the paper's intensity buffer)")
    light.add_argument("--exact", action="store_true", help="exact visibility of the whole light (default)")
    p.add_argument("--method", choices=("closed-form", "paper"),
                   help="closed-form (default) or the paper's five-point cross ratios")
    p.add_argument("--strength", type=float, help="shadow darkness in [0, 1] (default 0.6)")
    p.add_argument("--light-range", metavar="MU0,MU1", help="the light as a part of the baseline C_A (0) -> C_B (1); default 0,1")
    p.add_argument("--height-ratio", type=float, metavar="RHO",
                   help="h_B / h_A of the cameras above the base plane (default: from intrinsics, else 1)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="shadowpair", description="Soft shadows of a linear light between two camera centres, from two photos.")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)

    run = sub.add_parser("run", help="synthesize the shadow for a photo pair")
    run.add_argument("image_a")
    run.add_argument("image_b")
    run.add_argument("--points", metavar="JSON",
                     help="known correspondences (schema in the README); without it everything is detected")
    run.add_argument("--out", required=True, metavar="DIR", help="output folder")
    _add_overwrite_option(run)
    _add_config_options(run)
    _add_shadow_options(run)

    demo = sub.add_parser("demo", help="run on the bundled default scene")
    demo.add_argument("--out", default="out/demo", metavar="DIR", help="output folder (default out/demo)")
    demo.add_argument("--scene", default=None, help="bundled scene name (default: the demo default)")
    demo.add_argument("--points", action="store_true",
                      help="use the scene's known correspondences instead of detecting everything")
    _add_overwrite_option(demo)
    _add_config_options(demo)
    _add_shadow_options(demo)

    batch = sub.add_parser("batch", help="run many pairs (subfolders with a.png, b.png, and optionally points.json)")
    batch.add_argument("folder")
    batch.add_argument("--out", required=True, metavar="DIR", help="output folder: one subfolder per pair and summary.csv")
    batch.add_argument("--workers", type=int, default=1, metavar="N", help="pairs in parallel processes (default 1)")
    batch.add_argument("--detect", action="store_true", help="ignore points.json files and detect everything")
    _add_overwrite_option(batch)
    _add_config_options(batch)
    _add_shadow_options(batch)

    bench = sub.add_parser(
        "bench", help="chart speed against accuracy of the shadow methods and of the automatic run on the bundled scenes"
    )
    bench.add_argument("--out", default="bench/out", metavar="DIR", help="where bench.csv, bench_auto.csv and the charts go")
    bench.add_argument("--scenes", default=None, help="comma-separated scene names (default: all but 'curved')")
    bench.add_argument("--repeats", type=int, default=3, help="timing repeats per point (median)")
    bench.add_argument("--quick", action="store_true",
                       help="a tiny configuration: N in {2, 8}, paper N=8, one repeat; automatic part: "
                            "opencv_sift, balanced, the first scene (unless --backends / --presets say otherwise)")
    bench.add_argument("--oracle", action=argparse.BooleanOptionalAction, default=True,
                       help="the shadow methods on the scenes' oracle correspondences (default on)")
    bench.add_argument("--auto", action=argparse.BooleanOptionalAction, default=True,
                       help="the automatic run for each feature backend x preset (default on)")
    bench.add_argument("--backends", default=None, metavar="A,B",
                       help="feature backends of the automatic part (default opencv_sift,opencv_orb,kornia_dog)")
    bench.add_argument("--presets", default=None, metavar="A,B",
                       help=f"presets of the automatic part (default {','.join(PRESETS)})")
    bench.add_argument("--stability", default=None, metavar="DIR",
                       help="also run the stability study (shadowpair stability, every axis) into DIR, so that one "
                            "command regenerates every chart")

    stab = sub.add_parser("stability", help="where each shadow method breaks under noise, few or degenerate points, "
                          "short baselines and degraded photos, and whether it warns")
    stab.add_argument("--out", default="bench/stability", metavar="DIR", help="where the CSVs and stability.png go")
    stab.add_argument("--axes", default=None, help="comma-separated axes (default: all)")
    stab.add_argument("--seeds", type=int, default=3, help="random scenes per level")
    stab.add_argument("--draws", type=int, default=2, help="noise draws per scene")
    stab.add_argument("--quick", action="store_true", help="the mildest and harshest level of each axis, one seed, one draw")

    cfg = sub.add_parser("config", help="configuration tools")
    cfg_sub = cfg.add_subparsers(dest="config_command", parser_class=_Parser)
    show = cfg_sub.add_parser("show", help="print a resolved config as TOML")
    _add_config_options(show)

    ev = sub.add_parser("evaluate", help="score a run's outputs against a bundled scene's truth")
    ev.add_argument("out_dir")
    ev.add_argument("--scene", required=True)
    return parser


def _shadow_overrides(args: argparse.Namespace) -> dict:
    shadow: dict = {}
    if args.method is not None:
        shadow["method"] = args.method
        if args.method == "paper":
            shadow["exact"] = False
    if args.lights is not None:
        shadow["lights"], shadow["exact"] = args.lights, False
    if args.exact:
        shadow["exact"] = True
    if args.strength is not None:
        shadow["strength"] = args.strength
    if args.light_range is not None:
        shadow["light_range"] = args.light_range
    if args.height_ratio is not None:
        if not args.height_ratio > 0:
            raise CliError(f"--height-ratio must be positive, got {args.height_ratio}")
        shadow["height_ratio"] = args.height_ratio
    return {"shadow": shadow} if shadow else {}


def _config(args: argparse.Namespace, with_shadow: bool = True) -> Config:
    config = resolve(args.preset, args.config, args.set)
    if with_shadow:
        if args.method == "paper" and args.exact:
            raise CliError("--exact needs --method closed-form: the paper's method samples lights (use --lights N)")
        config = apply_overrides(config, _shadow_overrides(args))
    return config


def _print_result(result, out_dir) -> None:
    for w in result.warnings:
        print(f"shadowpair: warning: {w}", file=sys.stderr)
    t = result.report.timings_s
    print(f"wrote {', '.join(sorted(result.files()))} to {out_dir}")
    # the run's own wall time: the stages that run beside the others overlap them
    print("timings: " + ", ".join(f"{k} {v * 1000:.0f} ms" for k, v in t.items()) + f" (run {result.report.total_s:.2f} s)")


def _run(args: argparse.Namespace, image_a, image_b, points, config: Config, intrinsics=None, protect: tuple = ()):
    """:func:`pipeline.api.run_and_save` into ``args.out``: its result, or None after printing a
    failed detection as one line (its diagnostics are saved in ``args.out``). Neither the
    ``--config`` file nor the files in ``protect`` are ever replaced."""
    from .api import DetectionFailed, run_and_save

    try:
        return run_and_save(image_a, image_b, args.out, points, config, intrinsics, overwrite=args.overwrite,
                            protect=((args.config,) if args.config else ()) + protect)
    except DetectionFailed as exc:
        print(f"shadowpair: error: {exc} (diagnostics in {args.out}/report.json and overlay_a/b.png)", file=sys.stderr)
        return None


def _cmd_run(args: argparse.Namespace) -> int:
    from .run import import_for

    config = _config(args)
    import_for(config)
    result = _run(args, args.image_a, args.image_b, args.points, config)
    if result is None:
        return EXIT_DETECTION_FAILED
    _print_result(result, args.out)
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    """The main job on a bundled scene: the automatic run (``--points``: the scene's known
    correspondences), then its scores against the rendered truth."""
    from .run import import_for
    from .scenes import DEFAULT_SCENE

    config = _config(args)
    import_for(config)
    scene = _load_scene(args.scene or DEFAULT_SCENE)
    print(f"demo: scene '{scene.name}' ({scene.path}), {'known points' if args.points else 'everything detected'}")
    # The bundled scene knows its cameras: with known points, their intrinsics let the run
    # estimate the height ratio, as a user's calibrated cameras would.
    intrinsics = {v: scene.cameras[v].K for v in "ab"} if args.points and scene.cameras else None
    # the bundled scene's own files are inputs too, whether the run reads them or not
    folder = (scene.path / "truth.npz", scene.path / "scene.json") if scene.path else ()
    scene_files = tuple(p for p in (scene.points_path, *folder) if p)
    result = _run(args, scene.image_a_path, scene.image_b_path, scene.points_path if args.points else None, config,
                  intrinsics, scene_files)
    if result is None:
        return EXIT_DETECTION_FAILED
    _print_result(result, args.out)
    from .evaluate import evaluate_run, format_table

    print(format_table(evaluate_run(args.out, scene)))
    return 0


def _cmd_batch(args: argparse.Namespace) -> int:
    from .batch import run_batch

    summary, rows = run_batch(args.folder, args.out, _config(args), args.workers, detect=args.detect,
                              overwrite=args.overwrite, protect=(args.config,) if args.config else ())
    failed = [r for r in rows if r["status"] != "ok"]
    print(f"{len(rows) - len(failed)} of {len(rows)} pairs ok; summary in {summary}")
    for r in failed:
        print(f"shadowpair: pair '{r['pair']}' failed: {r['message']}", file=sys.stderr)
    return 1 if failed else 0


def _names(value: str | None, default: list[str], available, what: str) -> list[str]:
    """Comma-separated names (``default`` when not given), each checked against ``available``."""
    names = value.split(",") if value else default
    unknown = [n for n in names if n not in available]
    if unknown:
        raise CliError(f"unknown {what} {unknown[0]!r}: expected one of {', '.join(available)}")
    return names


def _cmd_bench(args: argparse.Namespace) -> int:
    import csv

    from detectors.registry import FEATURE_BACKENDS

    from .bench import AUTO_BACKENDS, auto_combos, auto_table, run_auto_bench, run_bench, variants
    from .scenes import list_scenes

    available = list_scenes()
    names = _names(args.scenes, [s for s in available if s != "curved"], available, "scene")
    backends = _names(args.backends, [AUTO_BACKENDS[0]] if args.quick else list(AUTO_BACKENDS), FEATURE_BACKENDS, "backend")
    presets = _names(args.presets, ["balanced"] if args.quick else list(PRESETS), PRESETS, "preset")
    if args.repeats < 1:
        raise CliError(f"--repeats must be at least 1, got {args.repeats}")
    if not (args.oracle or args.auto or args.stability):
        raise CliError("--no-oracle and --no-auto leave nothing to run")
    repeats = 1 if args.quick else args.repeats
    if args.oracle:
        chosen = variants(sampled=(2, 8), paper=(8,)) if args.quick else variants()
        path = run_bench(args.out, names, chosen, repeats)
        print(f"wrote {path} and charts to {path.parent}")
    if args.auto:
        path = run_auto_bench(args.out, names[:1] if args.quick else names, auto_combos(backends, presets), repeats,
                              log=lambda line: print(f"bench auto: {line}", file=sys.stderr, flush=True))
        print(f"wrote {path} and {path.parent / 'chart_auto_pipeline.png'}")
        with open(path, newline="") as fh:
            print(auto_table(list(csv.DictReader(fh))))
    if args.stability:
        _run_stability(args.stability, None, 3, 2, args.quick)
    return 0


def _cmd_stability(args: argparse.Namespace) -> int:
    if args.seeds < 1 or args.draws < 1:
        raise CliError(f"--seeds and --draws must be at least 1, got {args.seeds} and {args.draws}")
    _run_stability(args.out, args.axes, args.seeds, args.draws, args.quick)
    return 0


def _run_stability(out: str, axes_arg: str | None, seeds: int, draws: int, quick: bool) -> None:
    from .stability import AXES, breakdown_table, run_study

    axes = _names(axes_arg, list(AXES), AXES, "axis")
    paths = run_study(out, axes, seeds, draws, quick,
                      progress=lambda line: print(f"stability: {line}", file=sys.stderr, flush=True))
    print(breakdown_table(paths[1]))
    print(f"wrote {', '.join(str(p) for p in paths)}")


def _cmd_config(args: argparse.Namespace) -> int:
    if args.config_command != "show":
        raise CliError("expected a subcommand: shadowpair config show [--preset P]")
    sys.stdout.write(to_toml(_config(args, with_shadow=False)))
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from .evaluate import evaluate_run, format_table

    scene = _load_scene(args.scene)
    try:
        result = evaluate_run(args.out_dir, scene)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    print(format_table(result))
    return 0


def _load_scene(name: str):
    from .scenes import load_scene

    try:
        return load_scene(name)
    except (ValueError, OSError) as exc:
        raise CliError(str(exc)) from None


COMMANDS = {"run": _cmd_run, "demo": _cmd_demo, "batch": _cmd_batch, "bench": _cmd_bench, "stability": _cmd_stability,
            "config": _cmd_config, "evaluate": _cmd_evaluate}


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    try:
        args = build_parser().parse_args(argv)
        if args.command is None:
            raise CliError("expected a command: run, demo, batch, bench, stability, config or evaluate (see shadowpair --help)")
        return COMMANDS[args.command](args)
    except (CliError, ConfigError, InputError, GeometryError) as exc:
        print(f"shadowpair: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except OSError as exc:
        print(f"shadowpair: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("shadowpair: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: still one line, with a way to see more
        if os.environ.get("SHADOWPAIR_DEBUG"):
            raise
        print(f"shadowpair: internal error: {type(exc).__name__}: {exc} (set SHADOWPAIR_DEBUG=1 for a traceback)",
              file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
