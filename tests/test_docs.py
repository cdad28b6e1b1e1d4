"""The API documentation builds (make docs: pdoc over the packages and the guide pages) and holds what it
should: every package, the public API's docstrings, the conventions page, the examples with the demo job."""

import html
import re
import runpy
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_docs_build(tmp_path):
    pytest.importorskip("pdoc", reason="the docs extra (pip install 'coafp[docs]'; make test installs it)")
    build = runpy.run_path(str(ROOT / "docs" / "build.py"))["build"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        index = build(tmp_path / "api")
    unresolved = [str(w.message) for w in caught if "does not resolve" in str(w.message)]
    assert not unresolved, unresolved            # every public name documented (the lazy collision ones too)
    assert index.is_file()
    constraints_page = (tmp_path / "api" / "constraints.html").read_text()
    assert "ClearanceReport" in constraints_page and "CollisionModel" in constraints_page
    for page in ("kinematics.html", "constraints.html", "planner.html", "experiments.html",
                 "planner/pipeline.html", "planner/outputs.html", "planner/view.html", "planner/check.html",
                 "coafp_conventions.html",
                 "coafp_examples.html"):
        assert (tmp_path / "api" / page).is_file(), page
    outputs = (tmp_path / "api" / "planner" / "outputs.html").read_text()
    assert "check_output_dir" in outputs and "Check, before any planning" in outputs
    conv = (tmp_path / "api" / "coafp_conventions.html").read_text()
    assert "Joint conventions of every output" in conv and "dh_from_controller" in conv
    examples = html.unescape(re.sub(r"<[^>]+>", "", (tmp_path / "api" / "coafp_examples.html").read_text()))
    demo = [ln for ln in (ROOT / "examples" / "jobs" / "demo.toml").read_text().splitlines() if "=" in ln]
    assert 'name = "demo"' in examples and all(ln.strip() in examples for ln in demo)   # the job, included
    assert "../shared" not in "".join(p.read_text() for p in (tmp_path / "api").rglob("*.html"))
