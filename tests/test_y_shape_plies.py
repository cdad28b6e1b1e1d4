"""The Y-shape ply experiment (thesis 6.4.1): JSON contract, steering limit met on every sample of the
curvature-limited ply, layers per branch from the A->B, B->C, A->C combination.

The 45 deg constant-angle ply and the curvature-limited ply are planned once (default course width,
8 tows = 25.4 mm); the command line is checked against that result.
"""

from __future__ import annotations

import io
import json
import math
from contextlib import redirect_stdout

import numpy as np
import pytest

from experiments import y_shape_plies
from planner.mandrels import YShape
from planner.paths import MIN_STEERING_RADIUS, course_width, y_shape_ply

KMAX = 1.0 / MIN_STEERING_RADIUS
Y = YShape()


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("ysp")
    return y_shape_plies.run(out_dir=str(out), figures=False, keep_plies=True,
                             plies=("45deg", "curvature_limited_45deg")), out


def test_run_summary(result):
    res, out = result
    names = [p["name"] for p in res["plies"]]
    assert names == ["45deg", "curvature_limited_45deg"]
    for p in res["plies"]:
        assert p["courses"] > 0 and 0 <= p["gap_pct"] <= 100 and 0 <= p["overlap_pct"] <= 100
        assert 0.0 <= p["over_limit_fraction"] <= 1.0
        ply, cov = res["objects"][p["name"]]
        assert p["courses"] == ply.n_courses and p["gap_pct"] == cov.gap_pct
        assert p["max_kg_per_m"] == pytest.approx(max(c.max_abs_geodesic_curvature() for c in ply.courses))
        # branch A starts two of the three routes: a full ply each, two layers
        assert p["layers_per_branch"]["A"] >= 2 and min(p["layers_per_branch"].values()) >= 1
    ca, cl = res["plies"]
    assert ca["layers_per_branch"] == {"A": 2, "B": 2, "C": 2}  # A->B + B->C + A->C
    assert cl["path"] == "curvature_limited" and cl["max_kg_per_m"] <= KMAX and cl["over_limit_fraction"] == 0.0
    # the constant-angle ply breaks the limit at the junction (the thesis's drawback)
    assert ca["max_kg_per_m"] > KMAX and ca["over_limit_fraction"] > 0
    assert (out / "table.md").read_text().count("\n|") >= 3
    assert json.loads((out / "summary.json").read_text())["mandrel"]["kind"] == "yshape"


def test_curvature_limited_ply_meets_the_limit_on_every_sample(result):
    ply, _ = result[0]["objects"]["curvature_limited_45deg"]
    n_start = math.ceil(2 * math.pi * Y.radius * math.cos(math.radians(45)) / ply.width)
    assert ply.n_courses >= 3 * n_start
    for c in ply.courses:
        assert np.all(np.abs(c.geodesic_curvature) <= KMAX), c.name
        assert np.max(Y.distance(c.points)) < 1e-12
    assert {"A", "B", "C", "junction"} <= set(np.concatenate([c.regions for c in ply.courses]))


def test_main_prints_the_json_line(result, monkeypatch, tmp_path):
    res, _ = result
    monkeypatch.setattr(y_shape_plies, "run", lambda **kw: res)
    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = y_shape_plies.main(["--json", "--out", str(tmp_path)])
    assert rc == 0
    data = json.loads(buf.getvalue().strip().splitlines()[-1])
    assert [p["name"] for p in data["plies"]] == [p["name"] for p in res["plies"]]
    for p in data["plies"]:
        assert set(p) == {"name", "path", "angle_deg", "courses", "max_kg_per_m", "over_limit_fraction", "gap_pct",
                          "overlap_pct", "layers_per_branch"}
        assert set(p["layers_per_branch"]) == {"A", "B", "C"}


def test_route_ply_targets_and_errors():
    with pytest.raises(ValueError, match="method"):
        y_shape_ply(Y, 0.0, 0.05, method="magic")
    with pytest.raises(ValueError, match="width"):
        y_shape_ply(Y, 0.0, -0.05)
    ply = y_shape_ply(Y, math.pi / 2, course_width(8), routes=[("A", "B")])
    assert ply.n_courses >= 1 and dict(ply.target_layers) == {"A": 1, "B": 1, "junction": 1}
    assert ply.meta["helix"] is True and len(ply.meta["paths"]) == 1  # one continuous helix of pitch W
    assert ply.angle == pytest.approx(math.atan(2 * math.pi * Y.radius / course_width(8)))
    for c in ply.courses:  # tows are cut where a course leaves A, B and the junction
        assert set(c.regions) <= {"A", "B", "junction"}
