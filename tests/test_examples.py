"""Every script in examples/ runs as a user would run it (each asserts its own oracles)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("[0-9][0-9]_*.py"))


def test_there_are_examples():
    assert len(EXAMPLES) >= 1


@pytest.mark.parametrize("script", EXAMPLES, ids=lambda p: p.name)
def test_example_runs(script, tmp_path):
    cwd, out = tmp_path / "cwd", tmp_path / "out"
    cwd.mkdir()
    env = {**os.environ, "MPLBACKEND": "Agg", "COAFP_EXAMPLE_OUT": str(out)}
    r = subprocess.run([sys.executable, str(script)], cwd=cwd, env=env, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, f"{script.name} failed:\n{r.stdout[-2000:]}\n{r.stderr[-4000:]}"
    assert r.stdout.strip(), f"{script.name} printed nothing"
    assert len(script.read_text().splitlines()) < 60, f"{script.name} is over 60 lines"
    assert not any(cwd.iterdir()), f"{script.name} wrote into the working directory: {sorted(cwd.iterdir())}"
    if script.name == "05_compare_figure.py":
        assert (out / "compare_margins.png").is_file()


def test_figure_example_default_output(tmp_path):
    """Without $COAFP_EXAMPLE_OUT the figure goes to ./out/examples (ignored by git), not into ``.``."""
    script = next(p for p in EXAMPLES if p.name == "05_compare_figure.py")
    env = {k: v for k, v in os.environ.items() if k != "COAFP_EXAMPLE_OUT"}
    env["MPLBACKEND"] = "Agg"
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-4000:]
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file()) == [
        "out/examples/compare_margins.png"
    ]
