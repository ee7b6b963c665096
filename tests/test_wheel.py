"""The package as a user installs it: a wheel, in a fresh virtual environment, run from a
folder outside the checkout.

Slow (a new environment with torch and OpenCV): ``-m "not wheel"`` skips it, and the
README's test command (which ``.ci/run`` runs) includes it.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.wheel


def _run(cmd: list[str], cwd: Path, env: dict | None = None, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, dict]:
    """(bin folder, environment) of a fresh venv holding only the built wheel and its dependencies."""
    root = tmp_path_factory.mktemp("wheel")
    built = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", str(root / "dist"), str(ROOT)], cwd=root)
    assert built.returncode == 0, built.stderr[-2000:]
    (wheel,) = (root / "dist").glob("shadowpair-*.whl")
    venv.create(root / "env", with_pip=True)
    bin_dir = root / "env" / ("Scripts" if os.name == "nt" else "bin")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "SHADOWPAIR_DATA")}
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    pip = [str(bin_dir / "python"), "-m", "pip", "install", "-q"]
    # torch pinned as the README's set-up pins it (a bare torch pulls a CUDA build)
    for args in (["torch==2.13.0"], [str(wheel)]):
        done = _run(pip + args, cwd=root, env=env)
        assert done.returncode == 0, done.stderr[-2000:]
    return bin_dir, env


def test_wheel_imports_from_the_environment_not_the_checkout(installed, tmp_path):
    bin_dir, env = installed
    code = "import pipeline, detectors.backends.opencv, shadow; print(pipeline.__file__)"
    done = _run([str(bin_dir / "python"), "-c", code], cwd=tmp_path, env=env)
    assert done.returncode == 0, done.stderr
    path = Path(done.stdout.strip()).resolve()
    assert ROOT not in path.parents and (bin_dir.parent in path.parents)


def test_wheel_demo_runs_outside_the_checkout(installed, tmp_path):
    bin_dir, env = installed
    done = _run([str(bin_dir / "shadowpair"), "demo", "--out", "demo"], cwd=tmp_path, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "box_markers" in done.stdout and "iou" in done.stdout.lower()
    report = json.loads((tmp_path / "demo" / "report.json").read_text())
    assert report["status"] == "ok" and report["views"]["a"]["shadow_pixels"] > 0


def test_wheel_run_on_a_users_pair(installed, tmp_path):
    bin_dir, env = installed
    for view in "ab":
        shutil.copy(ROOT / "data" / "scenes" / "box_markers" / f"{view}.png", tmp_path / f"photo_{view}.png")
    done = _run([str(bin_dir / "shadowpair"), "run", "photo_a.png", "photo_b.png", "--out", "out"], cwd=tmp_path, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    assert {"shadowed_a.png", "shadowed_b.png", "report.json"} <= {p.name for p in (tmp_path / "out").iterdir()}
