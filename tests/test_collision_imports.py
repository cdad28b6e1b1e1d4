"""The collision package: the geometry (bodies, mesh distance, model) does not load CasADi, only the bridge
does; the public names keep their import path."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# ``constraints/__init__`` loads the CasADi twins of the other margins (limits, singularities), so the parent
# package is stood in for by a bare namespace: what is measured is what the collision modules import
PROBE = f"""
import sys, types
pkg = types.ModuleType("constraints")
pkg.__path__ = [{str(ROOT / "constraints")!r}]
sys.modules["constraints"] = pkg
import numpy as np
from constraints.collision import CollisionBody, CollisionModel, surface_samples
from kinematics.cell import Cell
cell = Cell.default()
box = CollisionBody.box("b", "world", (0.2, 0.2, 0.2))
mesh = CollisionBody.mesh("m", "mandrel", [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
                          [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
model = CollisionModel.default(cell)
x = np.r_[0.0, -0.3, 0.4, 0.0, 0.5, 0.0, np.zeros(6), 0.0]
d = model.distances(x).distance
rep = model.check(np.vstack([x, x]))
assert np.all(np.isfinite(d)) and rep.distance.shape == (2, len(model.pairs))
print("geometry", "casadi" in sys.modules)
f = model.clearance_function(0.01)
print("bridge", "casadi" in sys.modules, float(np.max(np.abs(np.array(f(x)).ravel() - (d - 0.01)))) < 1e-9)
"""


def test_the_geometry_does_not_load_casadi_and_the_bridge_does():
    r = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, cwd=ROOT, timeout=300,
                       check=False)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["geometry", "False", "bridge", "True", "True"], r.stdout


def test_the_public_names_keep_their_path():
    import constraints
    import constraints.collision as c
    from constraints.collision.bodies import CollisionBody
    from constraints.collision.model import CollisionModel

    assert c.CollisionBody is CollisionBody and c.CollisionModel is CollisionModel
    assert set(c.__all__) == {"FRAMES", "Clearance", "ClearanceReport", "CollisionBody", "CollisionModel",
                              "PairDistance", "surface_samples"}
    assert constraints.CollisionModel is CollisionModel        # the lazy name of the parent package
