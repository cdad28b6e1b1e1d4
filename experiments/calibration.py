"""Chapter 5 experiment: pose from targets, fits and frames, kinematic calibration, the pose filter.

``python -m experiments.calibration [--json] [--out results/calibration] [--seed 0]``

Sections (each a key of the returned dict, figures and ``table.md`` in ``out_dir``):

- ``thesis_tables``: Tables 5-1..5-5 recomputed from their raw numbers;
- ``pose_estimation``: Monte-Carlo error of the least-squares pose with 4, 6, 8 targets under the C-Track's
  0.085 mm volumetric noise, against the first-order prediction from noise and target geometry;
- ``fits``: circle / sphere / plane centre errors against noise (0 .. 0.1 mm), and the frame F_b the §5.3.1
  procedure gives for the model's own joint layout;
- ``calibration``: per-leg identification from 60 D-optimally chosen poses with 0.05 mm target noise, from
  the nominal (thesis-average) geometry to a truth perturbed by ±2 mm / ±1°: parameter errors, the
  identifiability report, the pose error before and after;
- ``filter``: the SE(3) constant-acceleration filter (and the constant-velocity one) on a 29 Hz stream
  with random frame losses and blackouts of
  0.3 and 0.5 s, evaluated every 8 ms against the raw (held) stream at equal delay.

The last printed line (``--json``) is ``{"thesis_averages_mm": {...}, "param_rms_error_mm",
"pose_err_before_mm", "pose_err_after_mm", "filter_rms_ratio"}``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from kinematics.calibration import (
    DEFAULT_GROUPS,
    GROUPS,
    identify,
    load_thesis_tables,
    measure_joint_centres,
    parameter_errors,
    perturb_params,
    platform_pose_errors,
    sample_poses,
    select_poses,
    simulate_measured_poses,
    thesis_averages_mm,
)
from kinematics.fitting import define_base_frame, fit_circle, fit_plane, fit_sphere
from kinematics.platform import Rss6Platform
from kinematics.pose_filter import PoseFilter, RawPoseHold
from kinematics.tracking import (
    DEFAULT_NOISE_STD,
    PhotogrammetrySensor,
    default_targets,
    pose_covariance_from_targets,
    pose_from_targets,
)
from kinematics.transforms import T_from_pose, euler_zyx_from_matrix, pose_error

OUT_DEFAULT = Path("results") / "calibration"
MM = 1e3


def _rms3(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(np.asarray(e) ** 2, axis=-1))))


# ------------------------------------------------------------------------------------------------ sections


def thesis_tables() -> dict[str, Any]:
    tabs = load_thesis_tables()
    rows = []
    for num, tab in tabs.items():
        for name, p in tab.parameters.items():
            rows.append(
                {
                    "table": num,
                    "parameter": name,
                    "n": len(p.members),
                    "values_mm": p.values_mm.tolist(),
                    "average_mm": p.average_mm,
                    "stated_mm": p.stated_average_mm,
                    "spread_mm": float(np.ptp(p.values_mm)),
                }
            )
    return {"rows": rows, "averages_mm": thesis_averages_mm(tabs)}


def pose_estimation(rng: np.random.Generator, trials: int = 2000) -> dict[str, Any]:
    T = T_from_pose([0.05, -0.02, 0.15, 0.3, 0.1, -0.2])
    out: dict[str, Any] = {}
    for n in (4, 6, 8):
        b = default_targets(n, radius=0.18, height=0.02)
        C = pose_covariance_from_targets(b, T, DEFAULT_NOISE_STD)
        p_true = b @ T[:3, :3].T + T[:3, 3]
        e = np.empty((trials, 6))
        for k in range(trials):
            fit = pose_from_targets(b, p_true + DEFAULT_NOISE_STD * rng.standard_normal(b.shape), warn=False)
            e[k] = pose_error(T, fit.T)
        out[str(n)] = {
            "pos_rms_mm": _rms3(e[:, :3]) * MM,
            "pos_pred_mm": math.sqrt(np.trace(C[:3, :3])) * MM,
            "rot_rms_mrad": _rms3(e[:, 3:]) * 1e3,
            "rot_pred_mrad": math.sqrt(np.trace(C[3:, 3:])) * 1e3,
        }
        out[str(n)]["ratio"] = out[str(n)]["pos_rms_mm"] / out[str(n)]["pos_pred_mm"]
    t0 = time.perf_counter()
    b = default_targets(8)
    p = b + 1e-5
    for _ in range(500):
        pose_from_targets(b, p, warn=False)
    out["fit_time_us"] = (time.perf_counter() - t0) / 500 * 1e6
    return out


def fits(rng: np.random.Generator, trials: int = 100) -> dict[str, Any]:
    noise = [0.0, 1e-6, 1e-5, 2.9e-5, 5e-5, 1e-4]
    c_true = np.array([0.12, -0.2, 0.03])
    n_true = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
    e1 = np.cross(n_true, [1.0, 0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n_true, e1)
    th = np.linspace(-0.9, 0.9, 7)
    circle_pts = c_true + 0.038455 * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)
    res: dict[str, Any] = {
        "noise_mm": [s * MM for s in noise],
        "circle_mm": [],
        "sphere_mm": [],
        "plane_normal_mrad": [],
    }
    for s in noise:
        ec, es, ep = [], [], []
        for _ in range(trials if s > 0 else 1):
            ec.append(fit_circle(circle_pts + s * rng.standard_normal(circle_pts.shape)).centre - c_true)
            d = rng.standard_normal((8, 3))
            d[:, 2] = np.abs(d[:, 2]) + 0.3
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            q = c_true + 6.35e-3 * d
            es.append(fit_sphere(q + s * rng.standard_normal(q.shape)).centre - c_true)
            plane_pts = c_true + rng.uniform(-0.15, 0.15, (8, 1)) * e1 + rng.uniform(-0.15, 0.15, (8, 1)) * e2
            nf = fit_plane(plane_pts + s * rng.standard_normal(plane_pts.shape), up=n_true).normal
            ep.append(np.cross(nf, n_true))
        res["circle_mm"].append(_rms3(np.array(ec)) * MM)
        res["sphere_mm"].append(_rms3(np.array(es)) * MM)
        res["plane_normal_mrad"].append(_rms3(np.array(ep)) * 1e3)
    plat = Rss6Platform.thesis()
    A = plat.params.A
    fb = define_base_frame(A, range(1, 7), A, up=[0.0, 0.0, 1.0])
    res["model_Fb_rotation_deg"] = float(np.degrees(euler_zyx_from_matrix(fb.T[:3, :3])[0]))
    res["model_Fb_origin_mm"] = (fb.T[:3, 3] * MM).tolist()
    return res


def calibration(seed: int, n_poses: int = 60, target_noise: float = 0.05e-3) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    nominal_platform = Rss6Platform.thesis()
    nominal = nominal_platform.params
    truth = perturb_params(nominal, rng, length=2e-3, angle=math.radians(1.0))
    true_platform = Rss6Platform(truth)
    ns = target_noise / math.sqrt(3.0)
    cand = sample_poses(
        nominal_platform, 2000, rng, span=(30e-3, math.radians(8.0)), margin=0.05, also=(true_platform,)
    )
    poses = cand[select_poses(nominal_platform, cand, n_poses)]
    theta = nominal_platform.ik(poses)  # commanded with the nominal model
    reached = true_platform.fk(theta, guess=poses)
    T_meas = simulate_measured_poses(T_from_pose(reached), noise_std=ns, seed=seed + 1)
    prior = measure_joint_centres(truth, noise_std=ns, seed=seed + 2)
    t0 = time.perf_counter()
    pose_only = identify(nominal, theta, T_meas)
    fused = identify(nominal, theta, T_meas, prior=prior)
    t_id = time.perf_counter() - t0
    with_az = identify(nominal, theta, T_meas, groups=GROUPS)
    layout = fused.layout
    err_fused = parameter_errors(fused.params, truth, layout)
    err_pose = parameter_errors(pose_only.params, truth, layout)
    err_start = parameter_errors(nominal, truth, layout)
    test = sample_poses(
        nominal_platform,
        50,
        np.random.default_rng(seed + 3),
        margin=0.1,
        also=(true_platform, Rss6Platform(fused.params), Rss6Platform(pose_only.params)),
    )
    e_before = platform_pose_errors(nominal, truth, test)
    e_after = platform_pose_errors(fused.params, truth, test)
    e_pose = platform_pose_errors(pose_only.params, truth, test)
    idf = pose_only.identifiability
    sc = layout.scale(nominal)
    legs = []
    for i in range(6):
        legs.append(
            {
                "leg": i + 1,
                "L_true_mm": truth.L[i] * MM,
                "L_id_mm": fused.params.L[i] * MM,
                "r_true_mm": truth.r[i] * MM,
                "r_id_mm": fused.params.r[i] * MM,
                "offset_true_deg": math.degrees(truth.theta_offset[i]),
                "offset_id_deg": math.degrees(fused.params.theta_offset[i]),
                "A_err_mm": float(np.linalg.norm(fused.params.A[i] - truth.A[i]) * MM),
                "T_err_mm": float(np.linalg.norm(fused.params.T[i] - truth.T[i]) * MM),
            }
        )
    return {
        "n_poses": n_poses,
        "target_noise_mm": target_noise * MM,
        "n_params": layout.size,
        "groups": list(DEFAULT_GROUPS),
        "param_rms_start_mm": float(np.sqrt(np.mean(err_start**2)) * MM),
        "param_rms_pose_only_mm": float(np.sqrt(np.mean(err_pose**2)) * MM),
        "param_rms_mm": float(np.sqrt(np.mean(err_fused**2)) * MM),
        "param_max_mm": float(np.abs(err_fused).max() * MM),
        "param_errors_mm": dict(zip(layout.names, (err_fused * MM).tolist())),
        "param_errors_pose_only_mm": dict(zip(layout.names, (err_pose * MM).tolist())),
        "prior_std_mm": prior.std * MM,
        "loop_rms_before_mm": fused.rms_before * MM,
        "loop_rms_after_mm": fused.rms_after * MM,
        "identifiability": {
            "rank": idf.rank,
            "n_params": idf.n_params,
            "condition": idf.condition,
            "smallest_sv_ratio": float(idf.singular_values[-1] / idf.singular_values[0]),
            "weak_directions": [{"sv_ratio": w, "params": dict(c)} for w, c in idf.weak],
            "weakest_directions": [{"sv_ratio": w, "params": dict(c)} for w, c in idf.weakest],
            "correlated": [list(c) for c in idf.correlated],
            "std_pose_only_mm": float(np.sqrt(np.mean((idf.std * sc) ** 2)) * MM),
            "std_fused_mm": float(np.sqrt(np.mean((fused.identifiability.std * sc) ** 2)) * MM),
            "with_azimuth": {
                "rank": with_az.identifiability.rank,
                "n_params": with_az.identifiability.n_params,
                "condition": with_az.identifiability.condition,
                "correlated": [list(c) for c in with_az.identifiability.correlated],
            },
        },
        "pose_err_before_mm": _rms3(e_before[:, :3]) * MM,
        "pose_err_after_mm": _rms3(e_after[:, :3]) * MM,
        "pose_err_pose_only_mm": _rms3(e_pose[:, :3]) * MM,
        "rot_err_before_mrad": _rms3(e_before[:, 3:]) * 1e3,
        "rot_err_after_mrad": _rms3(e_after[:, 3:]) * 1e3,
        "identify_time_s": t_id,
        "legs": legs,
        "_series": {
            "err_start": err_start * MM,
            "err_pose": err_pose * MM,
            "err_fused": err_fused * MM,
            "names": layout.names,
            "e_before": np.linalg.norm(e_before[:, :3], axis=1) * MM,
            "e_after": np.linalg.norm(e_after[:, :3], axis=1) * MM,
        },
    }


def _truth_trajectory(t: float) -> np.ndarray:
    """A smooth platform motion (offsets of a few mm / degrees at 0.1..0.3 Hz) [m, rad]."""
    w = 2 * np.pi
    return T_from_pose(
        [
            0.010 * np.sin(w * 0.2 * t),
            0.008 * np.sin(w * 0.15 * t + 1.0),
            0.15 + 0.005 * np.sin(w * 0.25 * t),
            0.05 * np.sin(w * 0.2 * t),
            0.03 * np.sin(w * 0.3 * t),
            0.04 * np.cos(w * 0.1 * t),
        ]
    )


def filter_run(seed: int, duration: float = 12.0, model: str = "ca") -> dict[str, Any]:
    blackouts = ((3.0, 3.5), (7.0, 7.3))
    sensor = PhotogrammetrySensor(seed=seed, dropout_prob=0.05, target_visibility=0.95, blackouts=blackouts)
    filt, hold = PoseFilter(model=model), RawPoseHold()
    d = sensor.latency
    dt = 0.008
    ts, list_f, list_r, list_now, ages = [], [], [], [], []
    e_stamp_f, e_stamp_r = [], []
    steps = []
    for k in range(int(duration / dt)):
        t = k * dt
        m = sensor.measure(t, _truth_trajectory(t))
        t0 = time.perf_counter()
        if m is not None:
            filt.feed(m)
        est = filt.estimate(t - d)
        steps.append(time.perf_counter() - t0)
        if m is not None:
            hold.feed(m)
            Tt = _truth_trajectory(m.stamp)
            e_stamp_r.append(pose_error(Tt, m.T))
            e_stamp_f.append(pose_error(Tt, filt.estimate(m.stamp).T))
        if not filt.initialized or t < 1.0:
            continue
        T_ref = _truth_trajectory(t - d)
        ts.append(t)
        list_f.append(pose_error(T_ref, est.T))
        list_r.append(pose_error(T_ref, hold.estimate(t).T))
        list_now.append(pose_error(_truth_trajectory(t), filt.estimate(t).T))
        ages.append(est.age)
    tt = np.array(ts)
    e_f, e_r, e_now = np.array(list_f), np.array(list_r), np.array(list_now)
    in_bo = np.zeros(len(tt), dtype=bool)
    for a, b in blackouts:
        in_bo |= (tt >= a + d) & (tt < b + d)
    rms_f, rms_r = _rms3(e_f[:, :3]), _rms3(e_r[:, :3])
    return {
        "model": model,
        "rate_hz": sensor.rate_hz,
        "latency_s": d,
        "frames": sensor.frames,
        "lost": sensor.lost,
        "blackouts_s": [list(b) for b in blackouts],
        "max_age_s": float(np.max(ages)),
        "raw_rms_mm": rms_r * MM,
        "filter_rms_mm": rms_f * MM,
        "rms_ratio": rms_r / rms_f,
        "raw_rms_blackout_mm": _rms3(e_r[in_bo, :3]) * MM,
        "filter_rms_blackout_mm": _rms3(e_f[in_bo, :3]) * MM,
        "raw_rms_outside_mm": _rms3(e_r[~in_bo, :3]) * MM,
        "filter_rms_outside_mm": _rms3(e_f[~in_bo, :3]) * MM,
        "filter_max_blackout_mm": float(np.max(np.linalg.norm(e_f[in_bo, :3], axis=1)) * MM),
        "raw_rms_at_stamps_mm": _rms3(np.array(e_stamp_r)[:, :3]) * MM,
        "filter_rms_at_stamps_mm": _rms3(np.array(e_stamp_f)[:, :3]) * MM,
        "filter_now_rms_mm": _rms3(e_now[:, :3]) * MM,
        "step_median_us": float(np.median(steps) * 1e6),
        "step_p99_us": float(np.percentile(steps, 99) * 1e6),
        "_series": {
            "t": tt,
            "e_f": np.linalg.norm(e_f[:, :3], axis=1) * MM,
            "e_r": np.linalg.norm(e_r[:, :3], axis=1) * MM,
        },
    }


# ------------------------------------------------------------------------------------------------ output


def _figures(out: Path, res: dict[str, Any]) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    pe = res["pose_estimation"]
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ns = ["4", "6", "8"]
    x = np.arange(3)
    ax.bar(x - 0.2, [pe[n]["pos_rms_mm"] * 1e3 for n in ns], 0.4, label="Monte Carlo")
    ax.bar(x + 0.2, [pe[n]["pos_pred_mm"] * 1e3 for n in ns], 0.4, label="predicted")
    ax.set_xticks(x, [f"{n} targets" for n in ns])
    ax.set_ylabel("position RMS error [µm]")
    ax.set_title("Pose from targets, 0.085 mm volumetric noise")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "pose_estimation.png", dpi=120)
    plt.close(fig)
    files.append("pose_estimation.png")

    f = res["fits"]
    fig, ax = plt.subplots(figsize=(5, 3.5))
    nz = np.array(f["noise_mm"][1:])
    ax.loglog(nz, np.array(f["circle_mm"][1:]), "o-", label="circle centre (7 pts, ±0.9 rad arc)")
    ax.loglog(nz, np.array(f["sphere_mm"][1:]), "s-", label="sphere centre (8 probe pts)")
    ax.set_xlabel("point noise per axis [mm]")
    ax.set_ylabel("centre RMS error [mm]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fits.png", dpi=120)
    plt.close(fig)
    files.append("fits.png")

    c = res["calibration"]["_series"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    k = np.arange(len(c["names"]))
    a1.plot(k, np.abs(c["err_start"]), ".", label="nominal (thesis averages)")
    a1.plot(k, np.abs(c["err_pose"]), ".", label="poses only")
    a1.plot(k, np.abs(c["err_fused"]), ".", label="poses + joint-centre fits")
    a1.set_yscale("log")
    a1.set_xlabel("parameter (9 per leg)")
    a1.set_ylabel("|error| at the crank [mm]")
    a1.legend(fontsize=8)
    a2.hist(c["e_before"], bins=20, alpha=0.6, label="before")
    a2.hist(c["e_after"], bins=20, alpha=0.6, label="after")
    a2.set_xscale("symlog", linthresh=0.01)
    a2.set_xlabel("platform position error [mm]")
    a2.legend()
    fig.tight_layout()
    fig.savefig(out / "calibration.png", dpi=120)
    plt.close(fig)
    files.append("calibration.png")

    s = res["filter"]["_series"]
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.semilogy(s["t"], np.maximum(s["e_r"], 1e-4), lw=0.7, label="raw (held)")
    ax.semilogy(s["t"], np.maximum(s["e_f"], 1e-4), lw=0.7, label="SE(3) Kalman filter (CA)")
    for a, b in res["filter"]["blackouts_s"]:
        ax.axvspan(a, b, color="grey", alpha=0.2)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("position error at equal delay [mm]")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "filter.png", dpi=120)
    plt.close(fig)
    files.append("filter.png")
    return files


def _table(res: dict[str, Any]) -> str:
    lines = [
        "# Calibration (thesis ch. 5)",
        "",
        "## Tables 5-1..5-5 recomputed from the raw lengths",
        "",
        "| table | parameter | n | average [mm] | thesis [mm] | spread [mm] |",
        "|---|---|---|---|---|---|",
    ]
    for r in res["thesis_tables"]["rows"]:
        lines.append(
            f"| {r['table']} | {r['parameter']} | {r['n']} | {r['average_mm']:.4f} | "
            f"{r['stated_mm']:.3f} | {r['spread_mm']:.3f} |"
        )
    lines += [
        "",
        "## Pose from targets (0.085 mm volumetric)",
        "",
        "| targets | pos RMS [µm] | predicted [µm] | ratio | rot RMS [mrad] | predicted [mrad] |",
        "|---|---|---|---|---|---|",
    ]
    for n in ("4", "6", "8"):
        p = res["pose_estimation"][n]
        lines.append(
            f"| {n} | {p['pos_rms_mm'] * 1e3:.2f} | {p['pos_pred_mm'] * 1e3:.2f} | {p['ratio']:.3f} | "
            f"{p['rot_rms_mrad']:.4f} | {p['rot_pred_mrad']:.4f} |"
        )
    c = res["calibration"]
    lines += [
        "",
        f"## Per-leg identification ({c['n_poses']} poses, {c['target_noise_mm']} mm target noise)",
        "",
        "| leg | L true | L id | r true | r id | offset true [°] | offset id [°] | |ΔA| | |ΔT| |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for g in c["legs"]:
        lines.append(
            f"| {g['leg']} | {g['L_true_mm']:.3f} | {g['L_id_mm']:.3f} | {g['r_true_mm']:.3f} | "
            f"{g['r_id_mm']:.3f} | {g['offset_true_deg']:.3f} | {g['offset_id_deg']:.3f} | "
            f"{g['A_err_mm']:.3f} | {g['T_err_mm']:.3f} |"
        )
    i = c["identifiability"]
    lines += [
        "",
        (
            f"Parameter RMS error [mm at the crank]: start {c['param_rms_start_mm']:.3f}, poses only "
            f"{c['param_rms_pose_only_mm']:.3f}, poses + joint-centre fits {c['param_rms_mm']:.3f} "
            f"(max {c['param_max_mm']:.3f})."
        ),
        (
            f"Identifiability (poses only): rank {i['rank']}/{i['n_params']}, "
            f"condition {i['condition']:.0f}, "
            f"smallest singular value ratio {i['smallest_sv_ratio']:.2e}; with the crank azimuth: rank "
            f"{i['with_azimuth']['rank']}/{i['with_azimuth']['n_params']}, condition "
            f"{i['with_azimuth']['condition']:.0f}. Weakest directions (poses only): "
            + "; ".join(
                f"{w['sv_ratio']:.1e}: " + ", ".join(f"{k} {v:+.2f}" for k, v in w["params"].items())
                for w in i["weakest_directions"]
            )
            + "."
        ),
        (
            f"Pose error RMS [mm]: before {c['pose_err_before_mm']:.3f}, after {c['pose_err_after_mm']:.4f} "
            f"(poses only {c['pose_err_pose_only_mm']:.4f})."
        ),
        "",
    ]
    f = res["filter"]
    lines += [
        "## Pose filter (29 Hz, equal delay, every 8 ms)",
        "",
        (
            f"Raw RMS {f['raw_rms_mm']:.4f} mm, filter RMS {f['filter_rms_mm']:.4f} mm, "
            f"ratio {f['rms_ratio']:.2f}; "
            f"in blackouts raw {f['raw_rms_blackout_mm']:.3f} / filter {f['filter_rms_blackout_mm']:.3f} mm; "
            f"at the measurement stamps raw {f['raw_rms_at_stamps_mm']:.4f} / filter "
            f"{f['filter_rms_at_stamps_mm']:.4f} mm (model {f['model']}; constant-velocity model: ratio "
            f"{res['filter_cv']['rms_ratio']:.2f})."
        ),
        "",
    ]
    return "\n".join(lines)


def _strip(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _strip(v) for k, v in x.items() if not k.startswith("_")}
    if isinstance(x, (list, tuple)):
        return [_strip(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def run(out_dir: str | Path = OUT_DEFAULT, seed: int = 0, figures: bool = True) -> dict[str, Any]:
    """Run every section; write ``results.json``, ``table.md`` and figures to ``out_dir``; return results."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    res: dict[str, Any] = {
        "thesis_tables": thesis_tables(),
        "pose_estimation": pose_estimation(rng),
        "fits": fits(rng),
        "calibration": calibration(seed),
        "filter": filter_run(seed),
        "filter_cv": filter_run(seed, model="cv"),
    }
    res["summary"] = {
        "thesis_averages_mm": {k: round(v, 3) for k, v in res["thesis_tables"]["averages_mm"].items()},
        "param_rms_error_mm": res["calibration"]["param_rms_mm"],
        "pose_err_before_mm": res["calibration"]["pose_err_before_mm"],
        "pose_err_after_mm": res["calibration"]["pose_err_after_mm"],
        "filter_rms_ratio": res["filter"]["rms_ratio"],
    }
    if figures:
        res["figures"] = _figures(out, res)
    (out / "table.md").write_text(_table(res))
    clean = _strip(res)
    (out / "results.json").write_text(json.dumps(clean, indent=2))
    return res


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--json", action="store_true", help="print the full results as JSON before the summary line"
    )
    ap.add_argument("--out", default=str(OUT_DEFAULT))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-figures", action="store_true")
    a = ap.parse_args(argv)
    res = run(a.out, a.seed, figures=not a.no_figures)
    if a.json:
        print(json.dumps(_strip({k: v for k, v in res.items() if k != "summary"}), indent=1))
    else:
        c, f, p = res["calibration"], res["filter"], res["pose_estimation"]
        print(
            f"pose from targets: pos RMS {p['4']['pos_rms_mm'] * 1e3:.1f}/{p['6']['pos_rms_mm'] * 1e3:.1f}/"
            f"{p['8']['pos_rms_mm'] * 1e3:.1f} µm (4/6/8 targets), measured/predicted "
            f"{p['4']['ratio']:.2f}/{p['6']['ratio']:.2f}/{p['8']['ratio']:.2f}"
        )
        print(
            f"calibration: param RMS {c['param_rms_start_mm']:.3f} -> {c['param_rms_mm']:.4f} mm "
            f"(poses only {c['param_rms_pose_only_mm']:.3f}); pose error {c['pose_err_before_mm']:.3f} -> "
            f"{c['pose_err_after_mm']:.4f} mm"
        )
        print(
            f"filter: RMS raw {f['raw_rms_mm']:.4f} mm, filtered {f['filter_rms_mm']:.4f} mm "
            f"(x{f['rms_ratio']:.1f})"
        )
    print(json.dumps(res["summary"]))


if __name__ == "__main__":
    main()
