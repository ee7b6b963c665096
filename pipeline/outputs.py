"""Writing a run's outputs into a folder: all at once, never over an input, never over
another run's outputs unless asked.

A run's files go into a scratch folder inside the output folder and are moved in only
when every one of them was written, so a failed write leaves nothing behind. Before
anything is written, :func:`check_output_folder` refuses a folder where an output
would replace one of the run's inputs (the same file by any path: symlinks, ``./``,
``..``), and a folder that already holds a run's outputs unless ``overwrite`` is set.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from .points_io import InputError

__all__ = ["POINTS_RUN_OUTPUTS", "RUN_OUTPUTS", "check_output_folder", "staged_output"]

# What a run from given points writes; a detected run adds points.json and the overlays
# (a failed detection writes report.json, config.toml and the overlays): every file a run
# can write into its output folder is in RUN_OUTPUTS.
POINTS_RUN_OUTPUTS = ("visibility_a.npy", "visibility_b.npy", "shadowed_a.png", "shadowed_b.png", "report.json",
                      "config.toml")
RUN_OUTPUTS = (*POINTS_RUN_OUTPUTS, "points.json", "overlay_a.png", "overlay_b.png")


def _same_file(a: Path, b: Path) -> bool:
    """Whether two paths name one file: by inode when both exist, else by their resolved paths."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return a.resolve() == b.resolve()


def check_output_folder(out_dir: str | os.PathLike, names: Iterable[str], inputs: Iterable[str | os.PathLike | None],
                        overwrite: bool = False, flag: str = "--overwrite", previous: Iterable[str] = RUN_OUTPUTS,
                        what: str = "a run's outputs") -> None:
    """Raise :class:`InputError` (one line) when writing ``names`` into ``out_dir`` could lose data.

    Args:
        out_dir: the output folder (it need not exist).
        names: the file names the run will write there.
        inputs: the run's input files (None entries are skipped): none may be replaced.
        overwrite: allow replacing a previous run's outputs (never an input).
        flag: how the caller spells ``overwrite``, for the message.
        previous: the names that mark ``out_dir`` as holding ``what`` already.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"output folder '{out_dir}' is a file; expected a folder (or a path that does not exist)")
    names = tuple(names)
    for source in (Path(p) for p in inputs if p is not None):
        for name in names:
            if _same_file(out_dir / name, source):
                raise InputError(f"output '{out_dir / name}' would replace the input '{source}'; choose another "
                                 "output folder")
    if overwrite or not out_dir.is_dir():
        return
    held = sorted(n for n in previous if (out_dir / n).exists())
    if held:
        raise InputError(f"output folder '{out_dir}' already holds {what} ({', '.join(held)}); pass {flag} "
                         "to replace them, or choose another folder")


@contextmanager
def staged_output(out_dir: Path, replace_previous: bool = False) -> Iterator[Path]:
    """A scratch folder inside ``out_dir`` whose files move into it only if the block succeeds.

    Nothing is left behind on failure: the scratch folder goes, and so does ``out_dir``
    itself when this run created it. With ``replace_previous``, a previous run's outputs
    (:data:`RUN_OUTPUTS`) that this run does not write are removed when its own move in,
    so that the folder never mixes two runs.
    """
    created = not out_dir.exists()
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create output folder '{out_dir}': {exc.strerror}") from None
    scratch = Path(tempfile.mkdtemp(prefix=".shadowpair-", dir=out_dir))
    try:
        yield scratch
        written = {item.name for item in scratch.iterdir()}
        if replace_previous:
            for name in set(RUN_OUTPUTS) - written:
                (out_dir / name).unlink(missing_ok=True)
        for item in scratch.iterdir():
            os.replace(item, out_dir / item.name)
    except BaseException:
        if created:
            shutil.rmtree(out_dir, ignore_errors=True)
        raise
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
