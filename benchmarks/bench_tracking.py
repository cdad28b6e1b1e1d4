"""Timing of pose-from-targets, the sensor model, the SE(3) pose filter and the calibration (medians, p99).

Run: ``.venv/bin/python benchmarks/bench_tracking.py``; results go to benchmarks/RESULTS.md
("Tracking and calibration").
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small matrices: threads only add contention

import math
import time

import numpy as np

from kinematics.calibration import (
    identify,
    measure_joint_centres,
    perturb_params,
    sample_poses,
    select_poses,
    simulate_measured_poses,
)
from kinematics.platform import Rss6Platform
from kinematics.pose_filter import PoseFilter
from kinematics.tracking import PhotogrammetrySensor, default_targets, pose_from_targets
from kinematics.transforms import T_from_pose


def _stats(f, n: int) -> tuple[float, float]:
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts) * 1e6), float(np.percentile(ts, 99) * 1e6)


def main() -> None:
    rng = np.random.default_rng(0)
    T = T_from_pose([0.1, 0.2, 0.3, 0.3, -0.2, 0.5])
    for n in (4, 8):
        b = default_targets(n)
        p = b @ T[:3, :3].T + T[:3, 3] + 2.9e-5 * rng.standard_normal(b.shape)
        m, q = _stats(lambda b=b, p=p: pose_from_targets(b, p, warn=False), 3000)
        print(f"pose_from_targets ({n} targets): median {m:.1f} us, p99 {q:.1f} us")
    s = PhotogrammetrySensor(seed=0, latency_frames=0)
    m, q = _stats(lambda: s.capture(0.0, T), 2000)
    print(f"PhotogrammetrySensor.capture (8 targets, fit + covariance): median {m:.1f} us, p99 {q:.1f} us")
    for model in ("ca", "cv"):
        f = PoseFilter(model=model)
        meas = [s.capture(k / 29.0, T) for k in range(400)]
        for mm in meas[:10]:
            f.feed(mm)
        it = iter(meas[10:])
        m_u, q_u = _stats(lambda f=f, it=it: f.feed(next(it)), 390)
        t = [14.0]

        def est(f: PoseFilter = f, t: list[float] = t) -> None:
            t[0] += 0.008
            f.estimate(t[0])

        m_e, q_e = _stats(est, 3000)
        print(
            f"PoseFilter[{model}] update: median {m_u:.1f} us, p99 {q_u:.1f} us; "
            f"estimate (every 8 ms): median {m_e:.1f} us, p99 {q_e:.1f} us"
        )
    plat = Rss6Platform.thesis()
    truth = perturb_params(plat.params, rng)
    tp = Rss6Platform(truth)
    t0 = time.perf_counter()
    cand = sample_poses(plat, 2000, rng, span=(30e-3, math.radians(8.0)), margin=0.05, also=(tp,))
    idx = select_poses(plat, cand, 60)
    t_sel = time.perf_counter() - t0
    theta = plat.ik(cand[idx])
    Tm = simulate_measured_poses(
        T_from_pose(tp.fk(theta, guess=cand[idx])), noise_std=0.05e-3 / math.sqrt(3), seed=1
    )
    prior = measure_joint_centres(truth, noise_std=0.05e-3 / math.sqrt(3), seed=2)
    ts = []
    for _ in range(5):
        t0 = time.perf_counter()
        identify(plat.params, theta, Tm, prior=prior)
        ts.append(time.perf_counter() - t0)
    print(
        f"select_poses (2000 candidates -> 60): {t_sel:.2f} s incl. sampling; "
        f"identify (60 poses, 54 params, with prior): median {np.median(ts) * 1e3:.0f} ms"
    )


if __name__ == "__main__":
    main()
