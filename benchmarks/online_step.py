"""Benchmark: ``OnlineCorrector.step`` over real closed-loop runs (the experiments' courses).

``python benchmarks/online_step.py [--json] [--cycles 10000]``

Runs the Test One, Test Two and crossing courses (seeds 0, 1, ...) in the simulator, recording every
measurement the corrector received, until at least ``--cycles`` cycles were collected per policy. Then the
recorded stream is replayed through a fresh corrector of the same policy — deterministic, so it computes
exactly the commands of the real run (checked) — and each ``step`` is timed alone, as in the cell
controller's loop (timed inside the simulator the step also pays for the simulator's cache and BLAS-thread
traffic between cycles; those in-loop numbers are printed too). Goals: ``QpOffsets`` p50 <= 200 us and p99
<= 500 us (1/16 of the 8 ms cycle), ``RuleBasedOffsets`` p50 <= 50 us. The thread CPU time of each step is
printed too: on a shared machine the wall-clock p99 is set by the scheduler (the process waiting for a
core), the CPU time is the step's own. The step includes the safety supervisor; its checks run in the cycle's
commit (``commit_p50_us``: everything after the policy and the platform mover — the platform command and its
checks, the estimators' update, the flange target, its IK and checks, the new safe pair, the ``Command`` —,
compiled in the common case, else the reference path) and, for the QP, is given as a ratio to the raw OSQP
solve of the same problem in the same run (``osqp_p50_us``: OSQP's own ``info.run_time`` for each cycle's
problem, solved by a shadow solver set up as the policy's — the policy itself calls OSQP only on the cycles
where the equality-constrained optimum violates a row; ``interior_fraction``: the share where it does not;
``ratio_p50`` = step p50 / solve p50). The QP's own part of the step is timed per cycle too
(``linearise`` with the ``fill`` of ``q, l, u, Ax``, one compiled call; ``interior``: the
equality-constrained optimum and its rows' check; ``push`` = OSQP's ``update_data_*`` with the KKT refactor;
``solve`` (or ``solve_status``): OSQP's solve; ``*_p50_us``, and their sum ``qp_part_p50_us`` /
``qp_part_p99_us``). Last line with ``--json``: ``{"qp": {"p50_us", "p99_us", "cpu_p50_us", "cpu_p99_us",
"in_sim_p50_us", "in_sim_p99_us", "commit_p50_us", "commit_p99_us", "osqp_p50_us", "osqp_p99_us",
"ratio_p50", "ratio_p99", "interior_fraction", "linearise_p50_us", "interior_p50_us", "push_p50_us",
"solve_p50_us", "qp_part_p50_us", "qp_part_p99_us", "decide_cpu_p50_us", "decide_cpu_p99_us"}, "rule":
{...}, "cycles", "load"}``.

``--commands FILE`` (a check of a pure optimisation, not a benchmark): if FILE does not exist, the recorded
measurement streams and the commands computed from them (platform pose, flange target) are written to it
(pickle); if it exists, its streams are replayed through fresh correctors of this code and every command is
compared with the stored one (max difference printed; exit status 1 above ``--tol``, default 1e-9).
``--replay FILE`` times each step of the streams stored by ``--commands`` (wall and thread CPU p50/p99,
per policy, with the load average): the same inputs for two versions of the code, run back to back. Both
also take a file of ``"none"`` runs (``NoCorrection``) in the same format (``--commands`` records QP and rule
only).
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from kinematics.cell import Cell
from planner.online import NoCorrection, QpOffsets, RuleBasedOffsets
from planner.scenarios import JOINT_LIMIT, WRIST_CROSSING, WRIST_DIP, default_course_plan
from planner.simulate import simulate

PARTS = ("linearise", "interior", "push", "solve")
"""The QP's own parts of a step (``QpOffsets.linearise``, which fills the problem too — in its compiled call,
or by ``QpProblem.fill`` —, ``QpProblem.interior``: the equality-constrained optimum and its row check, and
on the cycles it does not hold ``QpProblem.push`` and ``.solve`` or ``.solve_status``: OSQP's update, solve
and status read; the unscaling and the output then run in ``decide``'s own compiled call, outside the
parts)."""
TIMED = (*PARTS, "decide")
"""Timed per cycle: the parts, and the whole ``QpOffsets.decide`` (the parts, its Python around them and the
output: the QP's own cost in the step), this one in thread CPU time."""


def bench(policy_cls, cycles: int) -> dict:
    """Step times [us] of at least ``cycles`` recorded cycles: replayed alone (``replay``) and as timed
    inside the simulator (``in_sim``); plus the fallback count and the number of runs."""
    from planner.online import OnlineCorrector

    cell = Cell.default()
    specs = [WRIST_DIP, WRIST_CROSSING, JOINT_LIMIT]
    replay, cpu_t, in_sim, sv, solve, interiors, fallbacks, seed = [], [], [], [], [], [], 0, 0
    part_all: dict[str, list] = {nm: [] for nm in TIMED}
    while sum(len(t) for t in replay) < cycles:
        plan = default_course_plan(specs[seed % len(specs)])
        r = simulate(cell, plan, policy_cls(), seed=seed, record=True)
        in_sim.append(r.log.step_us[: r.log.length - 1].copy())
        fallbacks += r.corrector.counts["FALLBACK"]
        corr = OnlineCorrector(cell, plan, policy_cls())
        sup_t = [0.0]
        for nm in ("_commit_fast", "_commit"):        # the cycle after the mover (supervisor included)
            f = getattr(corr, nm)

            def timed(*a, _f=f, _t=sup_t):
                t0 = time.perf_counter()
                try:
                    return _f(*a)
                finally:
                    _t[0] += time.perf_counter() - t0
            setattr(corr, nm, timed)
        # the QP's own parts, timed per cycle: linearise with the fill (q, l, u, Ax), push (OSQP's
        # update_data_*: the KKT refactor), solve
        parts = {nm: np.zeros(len(r.measurements)) for nm in TIMED}
        part_t = {nm: [0.0] for nm in TIMED}
        pol = corr.policy
        prob = getattr(pol, "problem", None)
        if prob is not None:
            # solve: QpProblem.solve, or solve_status when decide unscales the solution in its own call
            for nm, obj, meth in (("linearise", pol, "linearise"), ("interior", prob, "interior"),
                                  ("push", prob, "push"), ("solve", prob, "solve"),
                                  ("solve", prob, "solve_status")):
                f = getattr(obj, meth)

                def timed_part(*a, _f=f, _t=part_t[nm]):
                    t0 = time.perf_counter()
                    try:
                        return _f(*a)
                    finally:
                        _t[0] += time.perf_counter() - t0
                setattr(obj, meth, timed_part)
            dec = pol.decide

            def timed_decide(st, _f=dec, _t=part_t["decide"]):
                c0 = time.thread_time()
                try:
                    return _f(st)
                finally:
                    _t[0] += time.thread_time() - c0
            pol.decide = timed_decide
        # each cycle's equilibrated problem, for the raw OSQP solve of it by a shadow solver after the timed
        # loop (the policy calls OSQP only on the cycles where the equality-constrained optimum violates a row)
        n_m = len(r.measurements)
        interior = np.zeros(n_m, dtype=bool)
        has_qp = np.zeros(n_m, dtype=bool)
        if prob is not None:
            data = [np.empty((n_m, a.size)) for a in (prob._qs, prob._lus, prob._Axs)]
        svt = np.empty(len(r.measurements))
        osq = np.full(len(r.measurements), np.nan)
        ts = np.empty(len(r.measurements))
        cs = np.empty(len(r.measurements))
        poses = np.empty((len(r.measurements), 6))
        clock, cpu = time.perf_counter, time.thread_time
        for i, m in enumerate(r.measurements):
            sup_t[0] = 0.0
            for t in part_t.values():
                t[0] = 0.0
            c0 = cpu()
            t0 = clock()
            cmd = corr.step(m)
            t1 = clock()
            cs[i] = cpu() - c0
            ts[i] = t1 - t0
            svt[i] = sup_t[0]
            for nm, t in part_t.items():
                parts[nm][i] = t[0]
            if prob is not None and cmd.info and "iter" in cmd.info:
                interior[i] = cmd.info["iter"] == 0 and cmd.info.get("status") == "solved"
                has_qp[i] = True
                for d, a in zip(data, (prob._qs, prob._lus, prob._Axs)):
                    d[i] = a
            poses[i] = cmd.platform_pose
        if prob is not None:
            shadow = prob.new_solver()
            m = prob.m
            for i in np.flatnonzero(has_qp):
                shadow.update(q=data[0][i], l=data[1][i, :m], u=data[1][i, m:], Ax=data[2][i])
                osq[i] = shadow.solve(raise_error=False).info.run_time
        if not np.array_equal(poses, r.log.pose_cmd[1: len(poses) + 1]):
            raise RuntimeError("replay differs from the run: the corrector is not deterministic")
        replay.append(ts * 1e6)
        interiors.append(interior)
        cpu_t.append(cs * 1e6)
        sv.append(svt * 1e6)
        solve.append(osq * 1e6)
        for nm in TIMED:
            part_all[nm].append(parts[nm] * 1e6)
        seed += 1
    return {**{f"part_{nm}": np.concatenate(part_all[nm]) for nm in TIMED},
            "replay": np.concatenate(replay), "cpu": np.concatenate(cpu_t), "in_sim": np.concatenate(in_sim),
            "commit": np.concatenate(sv), "osqp": np.concatenate(solve), "fallback_cycles": fallbacks,
            "interior": np.concatenate(interiors),
            "runs": seed}


def _commands(cell, plan, policy_cls, measurements) -> np.ndarray:
    """``(n, 22)``: each cycle's commanded platform pose (6) and flange target (16) of a fresh corrector."""
    from planner.online import OnlineCorrector

    corr = OnlineCorrector(cell, plan, policy_cls())
    out = np.empty((len(measurements), 22))
    for i, m in enumerate(measurements):
        cmd = corr.step(m)
        out[i, :6] = cmd.platform_pose
        out[i, 6:] = cmd.T_robot_flange.reshape(-1)
    return out


def check_commands(path: Path, cycles: int, tol: float) -> bool:
    """Record (``path`` missing) or compare (``path`` present) the commands of replayed streams; see above."""
    cell = Cell.default()
    specs = [WRIST_DIP, WRIST_CROSSING, JOINT_LIMIT]
    if not path.exists():
        runs = []
        for name, cls in (("qp", QpOffsets), ("rule", RuleBasedOffsets)):
            n, seed = 0, 0
            while n < cycles:
                spec = specs[seed % len(specs)]
                r = simulate(cell, default_course_plan(spec), cls(), seed=seed, record=True)
                runs.append((name, spec, seed, r.measurements, _commands(cell, default_course_plan(spec), cls,
                                                                         r.measurements)))
                n += len(r.measurements)
                seed += 1
        path.write_bytes(pickle.dumps(runs))
        print(f"recorded {len(runs)} runs, {sum(len(x[3]) for x in runs)} cycles -> {path}")
        return True
    runs = pickle.loads(path.read_bytes())
    classes = {"qp": QpOffsets, "rule": RuleBasedOffsets, "none": NoCorrection}
    worst = 0.0
    for name, spec, seed, meas, ref in runs:
        d = float(np.abs(_commands(cell, default_course_plan(spec), classes[name], meas) - ref).max())
        worst = max(worst, d)
        print(f"{name:5s} seed {seed}: {len(meas)} cycles, max |command - recorded| = {d:.3e}")
    print(f"max difference {worst:.3e} (tolerance {tol:g})")
    return worst <= tol


def replay_times(path: Path, repeat: int) -> dict:
    """Step times [us] (wall, thread CPU) over the streams stored in ``path``, ``repeat`` passes each."""
    from planner.online import OnlineCorrector

    cell = Cell.default()
    classes = {"qp": QpOffsets, "rule": RuleBasedOffsets, "none": NoCorrection}
    wall: dict[str, list] = {name: [] for name in classes}
    cpu: dict[str, list] = {name: [] for name in classes}
    clock, tcpu = time.perf_counter, time.thread_time
    for _ in range(repeat):
        for name, spec, _seed, meas, _ref in pickle.loads(path.read_bytes()):
            corr = OnlineCorrector(cell, default_course_plan(spec), classes[name]())
            for m in meas:
                c0 = tcpu()
                t0 = clock()
                corr.step(m)
                t1 = clock()
                cpu[name].append(tcpu() - c0)
                wall[name].append(t1 - t0)
    out = {}
    for name in wall:
        if not wall[name]:
            continue
        w, c = np.array(wall[name]) * 1e6, np.array(cpu[name]) * 1e6
        out[name] = {"cycles": len(w), "p50_us": round(float(np.percentile(w, 50)), 1),
                     "p99_us": round(float(np.percentile(w, 99)), 1),
                     "cpu_p50_us": round(float(np.percentile(c, 50)), 1),
                     "cpu_p99_us": round(float(np.percentile(c, 99)), 1)}
    out["load"] = round(os.getloadavg()[0], 2)
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--cycles", type=int, default=10_000)
    ap.add_argument("--commands", type=Path, default=None)
    ap.add_argument("--tol", type=float, default=1e-9)
    ap.add_argument("--replay", type=Path, default=None)
    ap.add_argument("--repeat", type=int, default=1)
    a = ap.parse_args(argv)
    if a.replay is not None:
        print(json.dumps(replay_times(a.replay, a.repeat)))
        return
    if a.commands is not None:
        sys.exit(0 if check_commands(a.commands, a.cycles, a.tol) else 1)
    out = {}
    n_min = None
    for name, cls in (("qp", QpOffsets), ("rule", RuleBasedOffsets), ("none", NoCorrection)):
        t0 = time.time()
        b = bench(cls, a.cycles)
        ts, si = b["replay"], b["in_sim"]
        p50, p90, p99 = np.percentile(ts, [50, 90, 99])
        s50, s99 = np.percentile(si, [50, 99])
        c50, c99 = np.percentile(b["cpu"], [50, 99])
        out[name] = {"p50_us": round(float(p50), 1), "p99_us": round(float(p99), 1),
                     "cpu_p50_us": round(float(c50), 1), "cpu_p99_us": round(float(c99), 1),
                     "in_sim_p50_us": round(float(s50), 1), "in_sim_p99_us": round(float(s99), 1)}
        v50, v99 = np.percentile(b["commit"], [50, 99])
        out[name]["commit_p50_us"] = round(float(v50), 1)
        out[name]["commit_p99_us"] = round(float(v99), 1)
        osq = b["osqp"][np.isfinite(b["osqp"])]
        extra = f" | commit (supervisor included) p50={v50:5.1f} p99={v99:6.1f} us"
        if osq.size:
            o50, o99 = np.percentile(osq, [50, 99])
            out[name].update({"osqp_p50_us": round(float(o50), 1), "osqp_p99_us": round(float(o99), 1),
                              "ratio_p50": round(float(p50 / o50), 2),
                              "ratio_p99": round(float(p99 / o99), 2)})
            fi = float(b["interior"].mean())
            out[name]["interior_fraction"] = round(fi, 4)
            extra += (f" | raw OSQP solve p50={o50:6.1f} p99={o99:6.1f} us, step/solve p50 {p50 / o50:.2f}x"
                      f" p99 {p99 / o99:.2f}x | OSQP not called (interior optimum) on {100 * fi:.1f} % of cycles")
        if b["part_solve"].any():
            qp_part = sum(b[f"part_{nm}"] for nm in PARTS)
            for nm in PARTS:
                out[name][f"{nm}_p50_us"] = round(float(np.percentile(b[f"part_{nm}"], 50)), 1)
            q50, q99 = np.percentile(qp_part, [50, 99])
            out[name]["qp_part_p50_us"] = round(float(q50), 1)
            out[name]["qp_part_p99_us"] = round(float(q99), 1)
            d50, d99 = np.percentile(b["part_decide"], [50, 99])
            out[name]["decide_cpu_p50_us"] = round(float(d50), 1)
            out[name]["decide_cpu_p99_us"] = round(float(d99), 1)
            extra += (" | QP part (linearise with the fill + interior + push + solve) p50="
                      + f"{q50:6.1f} p99={q99:6.1f} us ("
                      + ", ".join(f"{nm} {out[name][nm + '_p50_us']}" for nm in PARTS) + ")"
                      + f" | QpOffsets.decide thread CPU p50={d50:6.1f} p99={d99:6.1f} us")
        n_min = len(ts) if n_min is None else min(n_min, len(ts))
        print(f"{name:5s} cycles={len(ts):6d} wall p50={p50:6.1f} p90={p90:6.1f} p99={p99:7.1f}"
              f" max={ts.max():8.1f} us"
              f" | thread CPU p50={c50:6.1f} p99={c99:6.1f} us | in the simulator loop p50={s50:6.1f}"
              f" p99={s99:7.1f} us | fallback cycles={b['fallback_cycles']}{extra}"
              f" ({time.time() - t0:.0f} s)")
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    print(f"goals: qp p50 <= 200 us, p99 <= 500 us; rule p50 <= 50 us  (load average {load:.2f}, "
          f"{os.cpu_count()} cores)")
    if a.json:
        print(json.dumps({"qp": out["qp"], "rule": out["rule"], "cycles": int(n_min),
                          "load": round(load, 2)}))


if __name__ == "__main__":
    main()
