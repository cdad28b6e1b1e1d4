"""Timing of the serial-robot kinematics (kinematics.serial, issue 2): prints medians; ``--json`` adds a JSON line.

Goals: vectorised ``ik_all`` >= 1e6 branch solutions/s (1e4 poses x 8 branches <= 80 ms); single-pose ``ik``
median <= 50 us; ``ik`` >= 50x faster than the numerical IK a user would otherwise write: pinocchio's classic
damped-least-squares CLIK loop (``pin.log6``, ``Jlog6``, damping 1e-6, tolerance 1e-10 on |log6|) on
``robot.pinocchio_model()``, started from the generating configuration moved 0.2 rad (joint-space norm) in a
random direction; our ``ik`` gets that same configuration as ``near``.

Two CLIK step sizes: ``dt = 0.1`` as in pinocchio's example (linear convergence, ~200 iterations to 1e-10) and
``dt = 1`` (a Gauss-Newton step, the fastest variant of the same loop).

    .venv/bin/python benchmarks/bench_serial.py [--json] [--quick]
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Sequence

import numpy as np
import pinocchio as pin

from kinematics import UnreachableError
from kinematics.serial import SerialRobot, denso_vp6242g, fanuc_m20ia, wrap_angle
from kinematics.transforms import pose_error


def per_call_us(fn: Callable[[int], object], calls: int, warmup: int = 200) -> tuple[float, float]:
    """Median and 99th percentile [us] of single calls ``fn(i)``, ``i = 0 .. calls-1``, each timed alone."""
    for i in range(warmup):
        fn(i)
    t = np.empty(calls)
    clock = time.perf_counter_ns
    for i in range(calls):
        t0 = clock()
        fn(i)
        t[i] = clock() - t0
    return float(np.median(t)) * 1e-3, float(np.percentile(t, 99)) * 1e-3


def batch_ms(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time [ms] of ``repeats`` calls of ``fn`` (after one warm-up call)."""
    fn()
    t = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        fn()
        t.append(time.perf_counter_ns() - t0)
    return float(np.median(t)) * 1e-6


def clik(model: pin.Model, data: pin.Data, fid: int, oMdes: pin.SE3, q0: np.ndarray, dt: float,
         damp: float = 1e-6, eps: float = 1e-10, it_max: int = 1000) -> tuple[np.ndarray, bool, int]:
    """pinocchio's classic CLIK example loop at the flange frame; returns ``(q, converged, iterations)``."""
    q = q0.copy()
    eye = np.eye(6)
    for i in range(it_max):
        pin.framesForwardKinematics(model, data, q)
        iMd = data.oMf[fid].actInv(oMdes)
        err = pin.log6(iMd).vector
        if np.linalg.norm(err) < eps:
            return q, True, i
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)
        J = -pin.Jlog6(iMd.inverse()) @ J
        v = -J.T @ np.linalg.solve(J @ J.T + damp * eye, err)
        q = pin.integrate(model, q, v * dt)
    return q, False, it_max


def pose_err_norm(robot: SerialRobot, q: np.ndarray, T: np.ndarray) -> np.ndarray:
    """``|pose_error(fk(q), T)|`` per pose (mixed m / rad, as the CLIK tolerance)."""
    return np.linalg.norm(pose_error(robot.fk(q), T), axis=-1)


def bench_robot(robot: SerialRobot, rng: np.random.Generator, n_single: int, n_clik: int, repeats: int,
                dts: Sequence[float]) -> dict[str, float]:
    out: dict[str, float] = {}
    n_batch = 10_000
    q = robot.random_q(n_batch, rng)
    T = robot.fk(q)
    t = batch_ms(lambda: robot.ik_all(T), repeats)
    out["ik_all_1e4_ms"] = t
    out["ik_all_solutions_per_s"] = 8 * n_batch / (t * 1e-3)
    t = batch_ms(lambda: robot.ik(T, near=q), repeats)
    out["ik_batch_1e4_ms"] = t

    # single-pose calls on distinct poses, near = generating q moved 0.2 rad (the CLIK start)
    m = max(n_single, n_clik)
    qs, Ts = q[:m], T[:m]
    u = rng.normal(size=(m, 6))
    q0 = qs + 0.2 * u / np.linalg.norm(u, axis=1, keepdims=True)
    k = len(qs)
    out["ik_us"], out["ik_p99_us"] = per_call_us(lambda i: robot.ik(Ts[i % k], near=q0[i % k]), n_single)
    out["ik_home_us"], _ = per_call_us(lambda i: robot.ik(Ts[i % k]), n_single)
    out["fk_us"], out["fk_p99_us"] = per_call_us(lambda i: robot.fk(qs[i % k]), n_single)
    out["jacobian_us"], out["jacobian_p99_us"] = per_call_us(lambda i: robot.jacobian(qs[i % k]), n_single)

    # accuracy side by side on the first n_clik poses
    Tc, q0c, qc = Ts[:n_clik], q0[:n_clik], qs[:n_clik]
    ours, ok = np.zeros((n_clik, 6)), np.zeros(n_clik, bool)
    for i in range(n_clik):
        try:
            ours[i], ok[i] = robot.ik(Tc[i], near=q0c[i]), True
        except UnreachableError:
            pass
    e_ours = pose_err_norm(robot, ours, Tc)
    out["ik_success"] = float(np.mean(ok & (e_ours < 1e-9)))
    out["ik_err_median"], out["ik_err_max"] = float(np.median(e_ours[ok])), float(np.max(e_ours[ok]))
    out["ik_is_generating_q"] = float(np.mean(np.abs(wrap_angle(ours - qc)).max(axis=1) < 1e-8))

    model = robot.pinocchio_model()
    data = model.createData()
    fid = model.getFrameId("flange")
    targets = [pin.SE3(Tc[i][:3, :3].copy(), Tc[i][:3, 3].copy()) for i in range(n_clik)]
    for dt in dts:
        tag = f"clik_dt{dt:g}"
        res = [clik(model, data, fid, targets[i], q0c[i], dt) for i in range(min(20, n_clik))]  # warm-up
        times, res = np.empty(n_clik), []
        for i in range(n_clik):
            t0 = time.perf_counter_ns()
            res.append(clik(model, data, fid, targets[i], q0c[i], dt))
            times[i] = time.perf_counter_ns() - t0
        qk = np.array([r[0] for r in res])
        conv = np.array([r[1] for r in res])
        its = np.array([r[2] for r in res])
        e = pose_err_norm(robot, qk, Tc)
        out[f"{tag}_us"] = float(np.median(times)) * 1e-3
        out[f"{tag}_p99_us"] = float(np.percentile(times, 99)) * 1e-3
        out[f"{tag}_success"] = float(np.mean(conv))
        out[f"{tag}_iterations_median"] = float(np.median(its))
        out[f"{tag}_err_median"] = float(np.median(e[conv])) if conv.any() else float("nan")
        out[f"{tag}_err_max"] = float(np.max(e[conv])) if conv.any() else float("nan")
        out[f"{tag}_within_limits"] = float(np.mean(robot.within_limits(qk) & conv))
        same = np.abs(wrap_angle(qk - ours)).max(axis=1) < 1e-6
        out[f"{tag}_same_branch_as_ik"] = float(np.mean(same & conv & ok))
    # the ratio on the same poses and starts: ik timed on exactly the CLIK cases
    t_ik, _ = per_call_us(lambda i: robot.ik(Tc[i % n_clik], near=q0c[i % n_clik]), max(n_single, n_clik))
    for dt in dts:
        out[f"ratio_clik_dt{dt:g}_over_ik"] = out[f"clik_dt{dt:g}_us"] / t_ik
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", action="store_true", help="print a JSON line with the numbers last")
    ap.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    args = ap.parse_args()
    n_single, n_clik, repeats = (1000, 200, 5) if args.quick else (5000, 1000, 21)
    rng = np.random.default_rng(0)
    results: dict[str, dict[str, float]] = {}
    for robot in (fanuc_m20ia(), denso_vp6242g()):
        r = bench_robot(robot, rng, n_single, n_clik, repeats, dts=(0.1, 1.0))
        results[robot.name] = r
        print(f"{robot.name}")
        print(f"  ik_all, 1e4 poses: {r['ik_all_1e4_ms']:.1f} ms = {r['ik_all_solutions_per_s'] / 1e6:.2f} M branch "
              f"solutions/s   (ik, 1e4 poses with near: {r['ik_batch_1e4_ms']:.1f} ms)")
        print(f"  ik one pose: {r['ik_us']:.1f} us median, {r['ik_p99_us']:.1f} us p99 (near = q + 0.2 rad); "
              f"{r['ik_home_us']:.1f} us with near = home")
        print(f"  fk one q: {r['fk_us']:.1f} us (p99 {r['fk_p99_us']:.1f}); jacobian one q: {r['jacobian_us']:.1f} us "
              f"(p99 {r['jacobian_p99_us']:.1f})")
        print(f"  ik accuracy: success {r['ik_success']:.3f}, |pose error| median {r['ik_err_median']:.1e} max "
              f"{r['ik_err_max']:.1e}, returns the generating q {r['ik_is_generating_q']:.3f}")
        for dt in (0.1, 1.0):
            tag = f"clik_dt{dt:g}"
            print(f"  pinocchio CLIK dt={dt:g}: {r[tag + '_us']:.0f} us median (p99 {r[tag + '_p99_us']:.0f}), "
                  f"{r[tag + '_iterations_median']:.0f} iterations, success {r[tag + '_success']:.3f}, |pose error| "
                  f"median {r[tag + '_err_median']:.1e} max {r[tag + '_err_max']:.1e}, inside limits "
                  f"{r[tag + '_within_limits']:.3f}, same branch as ik {r[tag + '_same_branch_as_ik']:.3f}; "
                  f"ratio {r['ratio_' + tag + '_over_ik']:.0f}x")
    if args.json:
        print(json.dumps(results))


if __name__ == "__main__":
    main()
