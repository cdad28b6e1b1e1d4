"""Which crank plane is the thesis's platform? Both readings of Eq. 3-2 measured against the thesis's own
claims.

``python -m experiments.platform_geometry [--json]`` prints the evidence table of
``docs/platform_geometry.md``: for the vertical-crank reading (``rss6_thesis.toml``) and the horizontal-crank
reading (``rss6_horizontal.toml``), both with the calibrated r, L, a, b, c, d of Ch. 5 and the same crank
ends at theta = 0:

- **box** ([135] via §4.3.1: ±0.9948 rad is free of singularity and bifurcation): the 64 straight crank
  paths from 0 to the corners of the box, followed by FK continuation (0.01 rad steps); a path fails if a
  leg passes a tangency (type-I, the IK of the continued pose leaves the working branch or D_i -> 0), det A
  changes sign (type-II), or the FK from the home guess lands elsewhere than the continuation (bifurcation:
  the pose is not unique from the usual start). Also the largest symmetric box whose corner paths are all
  clean (bisection).
- **accuracy** (§3.4.3: x, z ±1 mm, y ±0.7 mm (y up), roll/pitch ±0.0044/0.0046 rad, yaw ±0.0036 rad,
  "determined from the actuator encoder accuracy"): worst-case pose error at home for |δθ_i| <= ε, ε fitted
  to the six figures; reported as the vertical/horizontal and yaw/tilt ratios (thesis 0.70 and 0.80).
- **workspace** (§4.2.1, Eq. 4-3..4-9: the sphere centres of a leg lie on a circle "on the x-z plane" at a
  height independent of theta, i.e. a horizontal circle, y up): the height spread of the crank end over a
  turn.
- **r of §5.4**: r is measured as the distance between vertical lines through A_i and B_i at whatever
  crank angle the robot stood at; the spread of that distance over the box.
- **bowl offset** (§3.4.2, mapped to z up: 13 mm lift, 8 mm horizontal, 4° about X; see
  :func:`kinematics.transforms.from_chapter3`): the cranks it needs from home.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
from typing import Any

import numpy as np

from kinematics.platform import HORIZONTAL_TOML, THESIS_TOML, Rss6Platform

# (label, data file, crank zero rotation [deg] or None = the file's 30 deg)
GEOMETRIES = (
    ("vertical, zero 0 deg (former layout)", THESIS_TOML, 0.0),
    ("horizontal, zero 0 deg", HORIZONTAL_TOML, 0.0),
    ("vertical, zero 30 deg (default, rss6_thesis)", THESIS_TOML, None),
    ("horizontal, zero 30 deg (rss6_horizontal)", HORIZONTAL_TOML, None),
)
BOX = 0.9948
# §3.4.3 accuracy, mapped to z up (chapter 3's y is the vertical): x, y horizontal 1 mm, z vertical 0.7 mm;
# roll/pitch (tilts) 0.0044/0.0046 rad, yaw (about the vertical) 0.0036 rad.
THESIS_ACCURACY = np.array(
    [1.0e-3, 1.0e-3, 0.7e-3, 0.0036, 0.0046, 0.0044]
)  # x, y, z, alpha(yaw), beta, gamma


def corner_paths(plat: Rss6Platform, box: float, step: float = 0.01) -> dict[str, Any]:
    """Follow the 64 straight crank paths 0 -> corners of [-box, box]^6 by FK continuation."""
    corners = np.array(list(itertools.product((-1.0, 1.0), repeat=6))) * box
    n = max(2, int(math.ceil(box / step)) + 1)
    home = plat.home_pose
    pose = np.repeat(home[None], len(corners), axis=0)
    tangency = np.zeros(len(corners), bool)
    flip = np.zeros(len(corners), bool)
    lost = np.zeros(len(corners), bool)
    bifurcation = np.zeros(len(corners), bool)
    det0 = np.sign(np.linalg.det(plat.jacobians(home).A))
    min_sqrtD = np.full(len(corners), np.inf)
    for s in np.linspace(0.0, 1.0, n)[1:]:
        th = s * corners
        res = plat.fk_detail(th, guess=pose, max_iter=50)
        lost |= ~res.converged
        pose = np.where(np.asarray(res.converged)[:, None], res.pose, pose)
        det = plat.ik_detail(pose)
        min_sqrtD = np.minimum(min_sqrtD, np.sqrt(np.maximum(det.discriminant, 0.0)).min(-1))
        tangency |= (
            ~np.all(np.abs(np.where(det.reachable, det.theta, np.inf) - th) < 1e-6, axis=-1) & res.converged
        )
        ok = np.asarray(det.reachable.all(-1))
        if ok.any():
            A = plat.jacobians(np.where(ok[:, None], pose, home)).A
            flip |= ok & (np.sign(np.linalg.det(A)) != det0)
    direct = plat.fk_detail(corners, guess=np.broadcast_to(home, corners.shape), max_iter=100)
    bifurcation = ~lost & (~direct.converged | (np.abs(direct.pose - pose).max(-1) > 1e-6))
    bad = tangency | flip | lost | bifurcation
    return {
        "paths": len(corners),
        "tangency": int(tangency.sum()),
        "det_A_sign_change": int(flip.sum()),
        "fk_lost": int(lost.sum()),
        "not_unique_from_home": int(bifurcation.sum()),
        "bad": int(bad.sum()),
        "min_sqrtD_over_L": float(min_sqrtD.min() / plat.params.L.min()),
    }


def largest_clean_box(plat: Rss6Platform, hi: float = 1.5, tol: float = 0.005) -> float:
    """Largest b such that every corner path of [-b, b]^6 is clean (bisection; 0.02 rad steps)."""
    lo = 0.0
    if corner_paths(plat, hi, 0.02)["bad"] == 0:
        return hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if corner_paths(plat, mid, 0.02)["bad"] == 0:
            lo = mid
        else:
            hi = mid
    return lo


def accuracy(plat: Rss6Platform) -> dict[str, Any]:
    """Worst-case pose error at home for |δθ_i| <= ε, ε fitted (least squares in log) to §3.4.3."""
    J = np.linalg.inv(plat.theta_jacobian(plat.home_pose))  # d pose / d theta (6, 6)
    per_rad = np.abs(J).sum(axis=1)  # worst case per unit ε
    eps = float(np.exp(np.mean(np.log(THESIS_ACCURACY / per_rad))))
    pred = per_rad * eps
    return {
        "encoder_eps_rad": eps,
        "predicted": pred.tolist(),
        "vertical_over_horizontal": float(pred[2] / max(pred[0], pred[1])),
        "yaw_over_tilt": float(pred[3] / max(pred[4], pred[5])),
        "max_rel_misfit": float(np.max(np.abs(np.log(pred / THESIS_ACCURACY)))),
    }


def crank_circle_height(plat: Rss6Platform) -> float:
    """Height spread [m] of crank end B_1 over a full turn (0 = horizontal circle, Eq. 4-7's reading)."""
    th = np.zeros((73, 6))
    th[:, 0] = np.linspace(-math.pi, math.pi, 73)
    B = plat.joint_points(np.broadcast_to(plat.home_pose, (73, 6)), th).B[:, 0]
    return float(np.ptp(B[:, 2]))


def horizontal_r_spread(plat: Rss6Platform, box: float = BOX) -> float:
    """Smallest horizontal distance A_i-B_i over |theta| <= box, divided by r (1 = r measured as in §5.4)."""
    th = np.linspace(-box, box, 41)[:, None] * np.ones(6)
    B = plat.joint_points(np.broadcast_to(plat.home_pose, (41, 6)), th).B
    return float((np.linalg.norm((B - plat.params.A)[..., :2], axis=-1) / plat.params.r).min())


def bowl_offset(plat: Rss6Platform, start: np.ndarray | None = None) -> dict[str, Any]:
    """Cranks for the §3.4.2 offset (13 mm lift, 8 mm horizontal, 4° about X) from ``start`` (default
    home)."""
    from kinematics.transforms import from_chapter3_offset

    start = plat.home_pose if start is None else start
    out = {}
    for nm, off in (
        ("z_up (0,-8,13) mm, 4 deg about X", from_chapter3_offset()),
        ("as coded before (0,13,8) mm", np.array([0.0, 0.013, 0.008, 0.0, 0.0, math.radians(4.0)])),
    ):
        det = plat.ik_detail(start + off)
        ok = bool(det.reachable.all())
        mx = float(np.abs(det.theta).max()) if ok else float("nan")
        out[nm] = {"reachable": ok, "max_crank_rad": mx, "in_box": bool(ok and mx <= plat.params.theta_limit)}
    return out


def run(clean_box: bool = True) -> dict[str, Any]:
    """The evidence table as a dict per geometry."""
    table: dict[str, Any] = {}
    for nm, path, zero in GEOMETRIES:
        plat = Rss6Platform.thesis(path, crank_zero_deg=zero)
        row: dict[str, Any] = {"home_height_mm": float(plat.home_pose[2] * 1e3)}
        row["box"] = corner_paths(plat, BOX)
        if clean_box:
            row["largest_clean_box_rad"] = largest_clean_box(plat)
        row["accuracy"] = accuracy(plat)
        row["crank_circle_height_spread_mm"] = crank_circle_height(plat) * 1e3
        row["horizontal_AB_over_r_min"] = horizontal_r_spread(plat)
        row["bowl_offset"] = bowl_offset(plat)
        table[nm] = row
    return table


def zero_scan(
    zeros: tuple[float, ...] = (0.0, 15.0, 22.5, 30.0, 37.5, 45.0, 52.5, 60.0),
) -> list[dict[str, Any]]:
    """Both crank planes over the crank zero rotation [deg]: clean corner paths, largest clean box, accuracy
    ratios and the bowl offset's largest crank."""
    rows = []
    for plane, path in (("vertical", THESIS_TOML), ("horizontal", HORIZONTAL_TOML)):
        for z in zeros:
            plat = Rss6Platform.thesis(path, crank_zero_deg=z)
            acc = accuracy(plat)
            off = bowl_offset(plat)["z_up (0,-8,13) mm, 4 deg about X"]
            rows.append(
                {
                    "plane": plane,
                    "zero_deg": z,
                    "home_height_mm": float(plat.home_pose[2] * 1e3),
                    "bad_corner_paths": corner_paths(plat, BOX, 0.02)["bad"],
                    "largest_clean_box_rad": largest_clean_box(plat, 1.6),
                    "vertical_over_horizontal": acc["vertical_over_horizontal"],
                    "yaw_over_tilt": acc["yaw_over_tilt"],
                    "offset_max_crank_rad": off["max_crank_rad"],
                }
            )
    return rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--no-clean-box", action="store_true", help="skip the largest-clean-box bisection")
    ap.add_argument("--scan", action="store_true", help="also scan the crank zero rotation (slow, ~2 min)")
    a = ap.parse_args(argv)
    t = run(clean_box=not a.no_clean_box)
    if a.scan:
        t["zero_scan"] = zero_scan()
    if a.json:
        print(json.dumps(t, indent=1))
        return
    for nm, row in t.items():
        print(f"== {nm}")
        print(json.dumps(row, indent=1))


if __name__ == "__main__":
    main()
