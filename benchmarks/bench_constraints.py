"""Timing of the constraints package (issue 3): prints medians and p99; ``--json`` adds a JSON line.

Goals: all margins of one 13-joint configuration <= 20 us (``CellMargins.evaluate``); head-vs-mandrel signed
distance on a 20 000-triangle mesh <= 200 us median. Also writes the constant-orientation workspace figure
(Fig. 4.2 B) and reports its volume.

    .venv/bin/python benchmarks/bench_constraints.py [--json] [--out results/workspace]
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable

import coal
import numpy as np
import trimesh

from constraints import (
    CellMargins,
    JointLimits,
    constant_orientation_workspace,
    serial_singularity,
    singularity_margins,
    workspace_figure,
)
from constraints.collision import CollisionModel
from kinematics import UnreachableError
from kinematics.cell import Cell
from kinematics.transforms import make_T


def per_call_us(fn: Callable[[int], object], calls: int, warmup: int = 100) -> tuple[float, float]:
    """Median and p99 [us] of single calls ``fn(i)``, each timed alone."""
    for i in range(warmup):
        fn(i)
    t = np.empty(calls)
    for i in range(calls):
        t0 = time.perf_counter_ns()
        fn(i)
        t[i] = time.perf_counter_ns() - t0
    return float(np.median(t)) * 1e-3, float(np.percentile(t, 99)) * 1e-3


def cylinder_mesh(r: float, L: float, nt: int, nz: int) -> trimesh.Trimesh:
    """Closed cylinder along z (base at z = 5 mm), ``2 nt (nz + 1)`` triangles."""
    th = np.linspace(0, 2 * np.pi, nt, endpoint=False)
    z = np.linspace(0.005, 0.005 + L, nz + 1)
    V = np.array([[r * np.cos(t), r * np.sin(t), zz] for zz in z for t in th])
    F = []
    for i in range(nz):
        for j in range(nt):
            a, b = i * nt + j, i * nt + (j + 1) % nt
            F += [[a, b, b + nt], [a, b + nt, a + nt]]
    cb, ct = len(V), len(V) + 1
    V = np.vstack([V, [0, 0, z[0]], [0, 0, z[-1]]])
    for j in range(nt):
        F += [[cb, (j + 1) % nt, j], [ct, nz * nt + j, nz * nt + (j + 1) % nt]]
    return trimesh.Trimesh(V, np.array(F), process=False)


def layup_configurations(cell: Cell, r: float, z0: float, z1: float, n: int, rng: np.random.Generator) -> list:
    """13-joint configurations with the roller on the cylinder's robot-facing side, normal to it."""
    out = []
    while len(out) < n:
        u, zz, psi = rng.uniform(np.pi - 1.0, np.pi + 1.0), rng.uniform(z0, z1), rng.uniform(-1.5, 1.5)
        nrm = np.array([np.cos(u), np.sin(u), 0.0])
        e_u = np.array([-np.sin(u), np.cos(u), 0.0])
        tx = np.cos(psi) * np.array([0, 0, 1.0]) + np.sin(psi) * e_u
        T = make_T(np.column_stack([tx, np.cross(-nrm, tx), -nrm]), r * nrm + [0, 0, zz])
        try:
            q = cell.robot.ik(cell.flange_target(T, cell.pose_home, 0.0))
        except UnreachableError:     # a branch outside the joint box: draw another contact
            continue
        out.append(np.r_[q, cell.pose_home, 0.0])
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--out", default="results/workspace")
    args = ap.parse_args()
    res: dict[str, object] = {}
    cell = Cell.default()
    rng = np.random.default_rng(0)

    # ---- margins of one configuration
    cm = CellMargins(cell)
    X = []
    while len(X) < 2000:
        pose = cell.pose_home + rng.uniform(-1, 1, 6) * np.r_[0.01, 0.01, 0.01, 0.04, 0.04, 0.04]
        if cell.platform.ik_detail(pose).reachable.all():
            X.append(np.r_[cell.robot.random_q(1, rng, 0.1)[0], pose, rng.uniform(-3, 3)])
    X = np.array(X)
    res["margins_rows"] = cm.size
    res["cell_margins_us"] = per_call_us(lambda i: cm.evaluate(X[i]), len(X))
    res["cell_margins_reference_us"] = per_call_us(lambda i: cm.reference(X[i]), 300)
    lim = JointLimits.from_cell(cell)
    res["position_margins_us"] = per_call_us(lambda i: lim.position_margins(X[i]), 500)
    res["singularity_margins_us"] = per_call_us(lambda i: singularity_margins(cell.robot, X[i, :6]), 500)
    res["serial_singularity_svd_us"] = per_call_us(lambda i: serial_singularity(cell.robot, X[i, :6]), 500)

    # ---- head vs mandrel, 20 000 triangles
    cyl = cylinder_mesh(0.12, 0.6, 200, 49)
    t0 = time.perf_counter()
    model = CollisionModel.default(cell, mandrel=cyl, pairs=[("head", "mandrel")])
    res["mesh_build_s"] = time.perf_counter() - t0
    res["mesh_triangles"] = len(cyl.faces)
    C = layup_configurations(cell, 0.12, 0.1, 0.5, 40, rng)
    res["head_mandrel_cylinder_us"] = per_call_us(lambda i: model.pair_distance(C[i % 40], 0, gradient=False), 400)
    res["head_mandrel_cylinder_grad_us"] = per_call_us(lambda i: model.pair_distance(C[i % 40], 0), 400)
    res["head_mandrel_cylinder_distance_mm"] = float(np.median([model.pair_distance(c, 0, False).distance
                                                                 for c in C]) * 1e3)
    # the same query with coal's single BVH (for comparison)
    bvh = coal.BVHModelOBBRSS()
    bvh.beginModel(len(cyl.faces), len(cyl.vertices))
    bvh.addVertices(np.asarray(cyl.vertices, float))
    bvh.addTriangles(np.asarray(cyl.faces, np.int64))
    bvh.endModel()
    req = coal.DistanceRequest()
    req.enable_signed_distance = True
    head = model.bodies["head"]

    def single_bvh(i: int) -> float:
        st = model._state(C[i % 40])
        T_h = model._frame(st, head.frame) @ head.T_frame_body
        T_m = model._frame(st, "mandrel")
        return coal.distance(bvh, coal.Transform3s(T_m[:3, :3].copy(), T_m[:3, 3].copy()), head.geometry,
                             coal.Transform3s(T_h[:3, :3].copy(), T_h[:3, 3].copy()), req, coal.DistanceResult())

    res["head_mandrel_cylinder_single_bvh_us"] = per_call_us(single_bvh, 100, warmup=5)
    sph = trimesh.creation.icosphere(subdivisions=5, radius=0.15)       # 20 480 triangles, point contact
    sph.apply_translation([0, 0, 0.16])
    ms = CollisionModel.default(cell, mandrel=sph, pairs=[("head", "mandrel")])
    S = []
    while len(S) < 40:
        v = rng.normal(size=3)
        v[0] = -abs(v[0]) - 0.5
        v /= np.linalg.norm(v)
        t = np.cross(v, [0, 0, 1.0])
        t /= np.linalg.norm(t)
        T = make_T(np.column_stack([t, np.cross(-v, t), -v]), 0.15 * v + [0, 0, 0.16])
        try:
            S.append(np.r_[cell.robot.ik(cell.flange_target(T, cell.pose_home, 0.0)), cell.pose_home, 0.0])
        except UnreachableError:     # a branch outside the joint box: draw another contact
            continue
    res["head_mandrel_sphere_us"] = per_call_us(lambda i: ms.pair_distance(S[i % 40], 0, gradient=False), 400)
    full = CollisionModel.default(cell, mandrel=cyl)
    res["all_pairs"] = len(full.pairs)
    res["all_pairs_grad_us"] = per_call_us(lambda i: full.distances(C[i % 40]), 100, warmup=5)

    # ---- platform workspace (Fig. 4.2 B)
    t0 = time.perf_counter()
    ws = constant_orientation_workspace(cell.platform, spacing=2e-3)
    res["workspace_s"] = time.perf_counter() - t0
    res["workspace_volume_cm3"] = ws.volume * 1e6
    res["workspace_extent_mm"] = [float(np.ptp(a[ws.inside.any(axis=tuple(j for j in range(3) if j != k))]) * 1e3)
                                  for k, a in enumerate(ws.axes)]
    wsb = constant_orientation_workspace(cell.platform, spacing=2e-3, actuator_box=True)
    res["workspace_box_volume_cm3"] = wsb.volume * 1e6
    res["figure"] = str(workspace_figure(ws, f"{args.out}/platform_workspace.png", platform=cell.platform))
    res["figure_box"] = str(workspace_figure(wsb, f"{args.out}/platform_workspace_box.png", platform=cell.platform))

    for k, v in res.items():
        if isinstance(v, tuple):
            print(f"{k:40s} median {v[0]:9.1f} us   p99 {v[1]:9.1f} us")
        else:
            print(f"{k:40s} {v}")
    if args.json:
        print(json.dumps(res))


if __name__ == "__main__":
    main()
