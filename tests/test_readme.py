"""The README's promises that code can check."""

import json
import re
from pathlib import Path

from pipeline.points_io import parse_points

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_readme_has_exactly_two_fresh_machine_commands_with_torch_pinned():
    commands = re.findall(r"^python3 -m venv .*$", README, flags=re.M)
    assert len(commands) == 2
    assert all("pip install torch==2.13.0" in c for c in commands)
    assert commands[0].endswith("shadowpair demo") and commands[1].endswith("python -m pytest")


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text()
    assert "Set up and run the tests:" in ci and 'bash -c "$test_command"' in ci
    assert '-eq 5' in ci


def test_points_example_in_readme_is_valid():
    block = README.split("### The points file", 1)[1].split("```json", 1)[1].split("```", 1)[0]
    pf = parse_points(json.loads(block))
    assert pf.correspondences.objects[0].base.sum() == 4


def test_python_example_runs_as_written(tmp_path):
    """The README's Python example, verbatim, in a fresh interpreter and an empty folder."""
    import subprocess
    import sys

    block = README.split("## Python", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    done = subprocess.run([sys.executable, "-c", block], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "detected" in done.stdout and "shadow pixels in A" in done.stdout
    assert (tmp_path / "out" / "api" / "report.json").is_file()


def test_readme_and_benchmarks_are_references_of_bounded_size():
    assert len(README.encode()) <= 10 * 1024
    assert len((ROOT / "BENCHMARKS.md").read_bytes()) <= 31 * 1024  # about 30 KB


def test_every_local_link_and_picture_in_the_readme_exists():
    for target in re.findall(r"\]\(([^)#]+)\)", README):
        if "://" not in target:
            assert (ROOT / target).exists(), target
