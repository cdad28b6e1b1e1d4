"""Timing of the 6-RSS platform kinematics (kinematics.platform): prints medians; ``--json`` adds a JSON line.

Goals (task brief): single-pose ik <= 20 us; vectorised ik >= 1e6 poses/s on 1e5 poses; fk iterations and
time from a guess within 5 mm / 2 deg.

    .venv/bin/python benchmarks/bench_platform.py [--json] [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable

import numpy as np

from kinematics.platform import Rss6Platform
from kinematics.platform_casadi import platform_ik_function
from kinematics.transforms import T_from_pose, pose_from_T, so3_exp


def per_call(fn: Callable[[], object], calls: int, repeats: int) -> tuple[float, float]:
    """Median and 99th percentile [s] of the per-call time over ``repeats`` runs of ``calls`` calls."""
    t = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        t.append((time.perf_counter() - t0) / calls)
    return float(np.median(t)), float(np.percentile(t, 99))


def near_guesses(poses: np.ndarray, rng: np.random.Generator, dp: float, dw: float) -> np.ndarray:
    """Poses displaced by exactly ``dp`` [m] and rotated by exactly ``dw`` [rad] in random directions."""
    n = len(poses)
    p = rng.normal(size=(n, 3))
    w = rng.normal(size=(n, 3))
    p *= dp / np.linalg.norm(p, axis=1, keepdims=True)
    w *= dw / np.linalg.norm(w, axis=1, keepdims=True)
    T = T_from_pose(poses)
    T[:, :3, 3] += p
    T[:, :3, :3] = so3_exp(w) @ T[:, :3, :3]
    return pose_from_T(T)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", action="store_true", help="print a JSON line with the numbers last")
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = ap.parse_args()
    reps = 5 if args.quick else 21

    plat = Rss6Platform.thesis()
    rng = np.random.default_rng(0)
    half = np.array([25e-3] * 3 + [math.radians(6.5)] * 3)
    cand = plat.home_pose + rng.uniform(-1, 1, (400_000, 6)) * half
    det = plat.ik_detail(cand)
    poses = cand[det.reachable.all(-1) & plat.in_actuator_range(det.theta)]
    n_batch = 100_000
    batch = np.resize(poses, (n_batch, 6))
    one = poses[0].copy()
    out: dict[str, float] = {}

    med, p99 = per_call(lambda: plat.ik(one), 2000, reps)
    out["ik_single_us"], out["ik_single_p99_us"] = med * 1e6, p99 * 1e6
    med, _ = per_call(lambda: plat.ik(batch), 1, reps)
    out["ik_batch_poses_per_s"] = n_batch / med
    med, _ = per_call(lambda: plat.ik_detail(batch), 1, reps)
    out["ik_detail_batch_poses_per_s"] = n_batch / med

    m = 2000
    theta = plat.ik(poses[:m])
    guess = near_guesses(poses[:m], rng, 5e-3, math.radians(2.0))
    res = [plat.fk_detail(theta[k], guess[k]) for k in range(m)]
    its = np.array([int(r.iterations) for r in res])
    err = max(float(np.max(np.abs(r.pose - poses[k]))) for k, r in enumerate(res))
    assert all(bool(r.converged) for r in res), "fk did not converge from a 5 mm / 2 deg guess"
    out["fk_iterations_median"], out["fk_iterations_max"] = float(np.median(its)), float(its.max())
    out["fk_pose_error_max"] = err
    k = int(np.argmax(its == np.median(its)))
    med, p99 = per_call(lambda: plat.fk(theta[k], guess[k]), 200, reps)
    out["fk_single_us"], out["fk_single_p99_us"] = med * 1e6, p99 * 1e6
    med, _ = per_call(lambda: plat.fk(theta, guess), 1, max(3, reps // 3))
    out["fk_batch_us_per_pose"] = med / m * 1e6

    med, _ = per_call(lambda: plat.jacobians(one), 1000, reps)
    out["jacobians_single_us"] = med * 1e6
    med, _ = per_call(lambda: plat.theta_jacobian(one), 1000, reps)
    out["theta_jacobian_single_us"] = med * 1e6
    f = platform_ik_function(plat.params)
    med, _ = per_call(lambda: f(one), 1000, reps)
    out["casadi_ik_call_us"] = med * 1e6

    print(f"platform ik, single pose        : {out['ik_single_us']:8.2f} us  "
          f"(p99 {out['ik_single_p99_us']:.2f}; goal <= 20)")
    print(f"platform ik, 1e5 poses          : {out['ik_batch_poses_per_s'] / 1e6:8.2f} M poses/s (goal >= 1)")
    print(f"platform ik_detail, 1e5 poses   : {out['ik_detail_batch_poses_per_s'] / 1e6:8.2f} M poses/s")
    print(f"platform fk from 5 mm / 2 deg   : iterations median {out['fk_iterations_median']:.0f}, "
          f"max {out['fk_iterations_max']:.0f} over {m} poses; max pose error {err:.1e}")
    print(f"platform fk, single pose        : {out['fk_single_us']:8.1f} us  "
          f"(p99 {out['fk_single_p99_us']:.1f})")
    print(f"platform fk, batch of {m}     : {out['fk_batch_us_per_pose']:8.2f} us/pose")
    print(f"platform jacobians (A, B)       : {out['jacobians_single_us']:8.1f} us")
    print(f"platform theta_jacobian         : {out['theta_jacobian_single_us']:8.1f} us")
    print(f"platform CasADi ik Function call: {out['casadi_ik_call_us']:8.1f} us")
    if args.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
