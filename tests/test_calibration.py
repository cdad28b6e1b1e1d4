"""Thesis Tables 5-1..5-5 and the per-leg identification of the 6-RSS geometry."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from kinematics.calibration import (
    GROUPS,
    JointCentrePrior,
    ParameterLayout,
    identifiability,
    identify,
    load_thesis_tables,
    loop_jacobian,
    loop_residuals,
    measure_joint_centres,
    parameter_errors,
    perturb_params,
    platform_pose_errors,
    sample_poses,
    select_poses,
    simulate_measured_poses,
    thesis_averages_mm,
)
from kinematics.errors import InvalidInputError
from kinematics.platform import THESIS_TOML, Rss6Platform
from kinematics.transforms import T_from_pose

PLAT = Rss6Platform.thesis()
NOM = PLAT.params


def test_thesis_tables_averages():
    avg = thesis_averages_mm()
    want = {"L": 163.724, "r": 38.455, "a": 50.767, "c": 353.883, "b": 279.226, "d": 208.886, "Lz": 39.616}
    assert set(avg) == set(want)
    for k, v in want.items():
        assert abs(avg[k] - v) <= 0.5e-3 + 1e-9, k  # the thesis rounds to 1 µm
    for tab in load_thesis_tables().values():
        for p in tab.parameters.values():
            assert abs(p.average_mm - p.stated_average_mm) <= 0.5e-3 + 1e-9
    assert len(load_thesis_tables()["5-1"].values_mm) == 6 and len(load_thesis_tables()["5-2"].values_mm) == 4


def test_thesis_averages_feed_the_platform_model():
    """One parameter source: the machine data file holds the averages of the tables."""
    with open(THESIS_TOML, "rb") as fh:
        data = tomllib.load(fh)
    avg = thesis_averages_mm()
    for key, sym in (
        ("rod_length", "L"),
        ("crank_radius", "r"),
        ("top_short", "a"),
        ("top_long", "c"),
        ("base_long", "b"),
        ("base_short", "d"),
    ):
        assert abs(data[key] - avg[sym]) <= 0.5e-3 + 1e-9


def test_layout_round_trip():
    lay = ParameterLayout(GROUPS)
    assert lay.size == 60 and lay.names[0] == "A1.x" and "azimuth6" in lay.names
    rng = np.random.default_rng(0)
    p = perturb_params(NOM, rng, groups=GROUPS)
    assert np.allclose(lay.pack(lay.unpack(lay.pack(p), NOM)), lay.pack(p), atol=1e-15)
    d = parameter_errors(p, NOM, lay) / lay.scale(NOM)
    assert np.all(np.abs(d[~lay.is_angle]) <= 2e-3) and np.all(np.abs(d[lay.is_angle]) <= math.radians(1.0))
    with pytest.raises(InvalidInputError, match="unknown group 'Q'"):
        ParameterLayout(("A", "Q"))
    with pytest.raises(InvalidInputError, match="legs"):
        ParameterLayout(legs=(0, 1))


_SPAN = (15e-3, math.radians(4.0))


def _data(truth, n=40, seed=0, span=_SPAN):
    rng = np.random.default_rng(seed)
    poses = sample_poses(PLAT, n, rng, span=span, also=(Rss6Platform(truth),))
    theta = PLAT.ik(poses)
    reached = Rss6Platform(truth).fk(theta, guess=poses)
    return theta, T_from_pose(reached), poses


def test_loop_residuals_against_platform():
    truth = perturb_params(NOM, np.random.default_rng(1), groups=GROUPS)
    theta, T, _ = _data(truth, 10)
    assert np.abs(loop_residuals(truth, theta, T)).max() < 1e-12
    wrong = loop_residuals(NOM, theta, T)
    from kinematics.transforms import pose_from_T

    assert np.allclose(wrong, Rss6Platform(NOM).loop_residual(pose_from_T(T), theta), atol=1e-13)
    assert np.abs(wrong).max() > 1e-4


def test_jacobian_finite_differences():
    lay = ParameterLayout(GROUPS)
    truth = perturb_params(NOM, np.random.default_rng(2), groups=GROUPS)
    theta, T, _ = _data(truth, 6)
    x = lay.pack(truth)
    _, J = loop_jacobian(lay, truth, theta, T)
    h = 1e-7
    Jn = np.empty_like(J)
    for j in range(lay.size):
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        Jn[:, j] = (
            loop_jacobian(lay, lay.unpack(xp, truth), theta, T)[0]
            - loop_jacobian(lay, lay.unpack(xm, truth), theta, T)[0]
        ) / (2 * h)
    assert np.abs(J - Jn).max() < 1e-7


def test_identify_noiseless_recovers_truth():
    truth = perturb_params(NOM, np.random.default_rng(3))
    theta, T, _ = _data(truth, 40, span=(30e-3, math.radians(8.0)))
    res = identify(NOM, theta, T)
    err = parameter_errors(res.params, truth, res.layout)
    assert np.abs(err).max() < 1e-8
    assert res.rms_after < 1e-10
    assert res.rms_before > 1e-5
    assert res.identifiability.rank == res.layout.size == 54


def test_identify_acceptance():
    """±2 mm / ±1°, 60 poses, 0.05 mm target noise: parameters to <= 0.1 mm RMS, pose error >= 5x lower."""
    rng = np.random.default_rng(10)
    truth = perturb_params(NOM, rng)
    tp = Rss6Platform(truth)
    cand = sample_poses(PLAT, 1000, rng, span=(30e-3, math.radians(8.0)), margin=0.05, also=(tp,))
    poses = cand[select_poses(PLAT, cand, 60)]
    theta = PLAT.ik(poses)
    ns = 0.05e-3 / math.sqrt(3)
    T = simulate_measured_poses(T_from_pose(tp.fk(theta, guess=poses)), noise_std=ns, seed=11)
    prior = measure_joint_centres(truth, noise_std=ns, seed=12)
    res = identify(NOM, theta, T, prior=prior)
    err = parameter_errors(res.params, truth, res.layout)
    assert np.sqrt(np.mean(err**2)) <= 0.1e-3
    assert np.sqrt(np.mean(parameter_errors(NOM, truth, res.layout) ** 2)) > 0.5e-3
    # predicted std is honest (within 2x of the actual RMS error)
    std = res.identifiability.std * res.layout.scale(NOM)
    assert 0.5 < np.sqrt(np.mean(err**2)) / np.sqrt(np.mean(std**2)) < 2.0
    test = sample_poses(PLAT, 30, np.random.default_rng(13), also=(tp, Rss6Platform(res.params)))
    before = np.linalg.norm(platform_pose_errors(NOM, truth, test)[:, :3], axis=1)
    after = np.linalg.norm(platform_pose_errors(res.params, truth, test)[:, :3], axis=1)
    assert np.sqrt(np.mean(before**2)) >= 5 * np.sqrt(np.mean(after**2))


def test_identifiability_finds_the_translation_gauge():
    """Pure translations: shifting A_i and t_i together changes nothing -> 3 null directions per leg."""
    rng = np.random.default_rng(4)
    home = PLAT.home_pose
    poses = home + np.c_[rng.uniform(-0.015, 0.015, (40, 3)), np.zeros((40, 3))]
    theta = PLAT.ik(poses)
    lay = ParameterLayout()
    _, J = loop_jacobian(lay, NOM, theta, T_from_pose(poses))
    rep = identifiability(J, lay, lay.scale(NOM), 1e-5)
    assert rep.rank == lay.size - 18
    assert len(rep.weak) >= 18
    # the gauge (A_i and t_i moved by the same vector) is in the null space; a lone A_i shift is not
    for i in range(6):
        for ax in "xyz":
            v = np.zeros(lay.size)
            v[lay.names.index(f"A{i + 1}.{ax}")] = v[lay.names.index(f"T{i + 1}.{ax}")] = 1.0
            assert np.abs(J @ v).max() < 1e-12
    lone = np.zeros(lay.size)
    lone[lay.names.index("A1.x")] = 1.0
    assert np.abs(J @ lone).max() > 0.1
    assert np.isinf(rep.condition) or rep.condition > 1e8


def test_select_poses_is_better_than_random():
    rng = np.random.default_rng(5)
    cand = sample_poses(PLAT, 300, rng, span=(30e-3, math.radians(8.0)))
    lay = ParameterLayout()

    def logdet(idx):
        _, J = loop_jacobian(lay, NOM, PLAT.ik(cand[idx]), T_from_pose(cand[idx]))
        J = (J / lay.scale(NOM)).reshape(len(idx), 6, -1)
        return sum(
            np.linalg.slogdet(J[:, i, 9 * i : 9 * i + 9].T @ J[:, i, 9 * i : 9 * i + 9])[1] for i in range(6)
        )

    sel = select_poses(PLAT, cand, 30)
    assert len(set(sel.tolist())) == 30
    assert logdet(sel) > logdet(np.arange(30))


def test_measure_joint_centres_noiseless():
    truth = perturb_params(NOM, np.random.default_rng(6))
    pr = measure_joint_centres(truth, noise_std=0.0, seed=0)
    assert np.abs(pr.A - truth.A).max() < 1e-9 and np.abs(pr.T - truth.T).max() < 1e-9


def test_identify_bad_input():
    truth = perturb_params(NOM, np.random.default_rng(7))
    theta, T, _ = _data(truth, 20)
    with pytest.raises(InvalidInputError, match="must match"):
        identify(NOM, theta[:5], T)
    th = theta.copy()
    th[3, 2] = np.nan
    with pytest.raises(InvalidInputError, match="theta: non-finite"):
        identify(NOM, th, T)
    with pytest.raises(InvalidInputError, match="need more poses"):
        identify(NOM, theta[:5], T[:5])
    with pytest.raises(InvalidInputError, match="prior.std"):
        identify(NOM, theta, T, prior=JointCentrePrior(NOM.A, NOM.T, 0.0))
    bad = T.copy()
    bad[0, :3, :3] *= 2
    with pytest.raises(InvalidInputError, match="T_base_top"):
        identify(NOM, theta, bad)
