"""The cell simulator (discrete time at the 8 ms path-update cycle).

Each cycle ``k`` (``t = k dt``):

1. the photogrammetry sensor (:class:`kinematics.tracking.PhotogrammetrySensor`: 29 Hz, noise of 0.085 mm
   volumetric by default, one frame of latency, dropouts, fewer than 4 visible targets -> no pose) sees
   the platform tool frame F_t^P; the encoders (serial joints, cranks, spindle) are read every cycle;
2. the :class:`planner.online.OnlineCorrector` turns that :class:`planner.online.Measurement` into a
   :class:`planner.online.Command`;
3. the serial robot's controller (:class:`SerialController`: nearest IK, joint servo with lag and rate
   limits, the Fanuc's stops at a joint limit and in |J5| <= 3.5 deg) follows the corrected flange target;
   the platform's crank servo (lag, crank rate and acceleration limits, the crank range) follows the
   commanded cranks (a first-order lag without feed-forward by default: the platform's own controller
   interpolates towards each new pose, thesis Fig. 7.10, so a moving command is followed ``v tau`` behind
   — the part of the platform's motion the corrector only learns through the sensor), its pose is the
   forward kinematics of the cranks; the spindle's servo follows the plan's angle;
4. every signal is logged (:class:`SimLog`), including the relative pose error of the roller on the mandrel
   against the plan (the synchronisation error of Eq. 6-7).

**The world is not the model** (``truth``, :class:`Truth`): the real platform's forward kinematics can use
other parameters than the corrector's model (:meth:`Truth.uncalibrated`: the per-leg rod and crank lengths the
thesis measured, Tables 5-1/5-2, where the model has their averages), its top can carry a constant pose
error, the real serial robot can have other DH parameters (:func:`perturbed_robot`: the errors of an
uncalibrated arm) and the sensor can black out for an interval. The serial controller keeps the *nominal*
model for its IK (a real controller does not know its errors); the real tool pose is ``FK_truth(q)``. The
sensor, the relative pose error and the log see the real poses of both machines; the corrector sees only
encoders and frames.

**The sensor sees both tool frames** (thesis §6.6, Eq. 6-40/6-41; ``SimOptions.see_serial``): the platform
tool frame F_t^P and the serial tool frame F_t^S (the roller) in the same frames
(:meth:`kinematics.tracking.PhotogrammetrySensor.measure_pair`), handed over as ``Measurement.frame`` and
``Measurement.serial_frame``.

**The DPM's limits** (thesis §7: the Fanuc's Dynamic Path Modification, modal, 8 ms update): the serial
controller adds the path correction it receives (``Command.correction``, relative to the plan's flange pose)
only up to ``SimOptions.dpm_max_step`` in change per cycle and, if set, ``SimOptions.dpm_max_correction`` in
size (off by default: the thesis's own experiments need more than its guess, :data:`DPM_MAX_CORRECTION`); a
clipped correction is applied clipped and recorded (``SimLog.dpm_clipped``) — a corrector that asks too much
sees it in the error. The thesis gives no numbers: both limits are ASSUMPTIONS (see :class:`SimOptions`).

**Stops**: the robot's own (joint limit, wrist zone, unreachable), and the safety supervisor's: when the
corrector holds the serial target for ``SimOptions.hold_stop_cycles`` consecutive cycles the run stops with
a :class:`Fault` of ``source="supervisor"`` naming the check.

A run is deterministic for a given ``seed`` (the sensor's random stream is the only randomness; the
perturbed robot of a :class:`Truth` has its own fixed seed).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from kinematics.tracking import DEFAULT_NOISE_STD, PhotogrammetrySensor
from kinematics.transforms import T_from_pose, inv_T, pose_error, pose_from_T, so3_exp

from .log import Metrics, SimLog
from .servo import WRIST_ZONE, Fault, JointServo, SerialController

if TYPE_CHECKING:
    from kinematics.cell import Cell
    from kinematics.platform import Rss6Platform
    from kinematics.serial import SerialRobot
    from planner.online import Command, Measurement, OnlineCorrector, Policy
    from planner.plan import Plan

Array = np.ndarray

__all__ = ["DPM_MAX_CORRECTION", "DPM_MAX_STEP", "UNCALIBRATED_SERIAL_FEEDFORWARD", "SimOptions", "SimResult",
           "Truth", "default_sensor",
           "perturbed_robot", "simulate"]

# Tables 5-1 / 5-2 of the thesis: the per-leg lengths measured before calibration [mm] (legs 1 and 6 of
# Table 5-2 were not visible to the C-Track: their deviation is taken as zero, an assumption)
TABLE_5_1_L_MM = (159.396, 166.861, 162.066, 165.651, 163.263, 165.105)
TABLE_5_2_R_MM = (None, 38.037, 37.530, 39.230, 39.024, None)

ROBOT_LENGTH_ERROR_MM = (0.2, 0.5)
"""Size range of the DH length errors of an uncalibrated arm (a_1..a_4, d_1, d_4, d_6) [mm]. ASSUMPTION: a
plausible uncalibrated industrial arm (the thesis gives no numbers for the serial robot)."""
ROBOT_OFFSET_ERROR_DEG = (0.01, 0.05)
"""Size range of the joint zero-offset errors (all six joints) [deg]. ASSUMPTION, as above."""
UNCALIBRATED_ROBOT_SEED = 0
"""The seed of the perturbed robot of :meth:`Truth.uncalibrated` (one fixed uncalibrated arm)."""
UNCALIBRATED_SERIAL_FEEDFORWARD = 0.95
"""The velocity feed-forward gain of the uncalibrated world's serial servo (:meth:`Truth.uncalibrated`): a
feed-forward 5 % off, so a moving command is followed ``0.05 v tau`` behind (0.05 x 80 mm/s x 12 ms = 0.05 mm
at the fastest lay-up). ASSUMPTION (the thesis gives no figure for the R-30iB's feed-forward)."""

DPM_MAX_CORRECTION = (0.03, math.radians(3.0))
"""The largest path correction the DPM accepts, (position [m], rotation [rad]) of the correction's norm.
ASSUMPTION (the thesis names modal DPM at 8 ms, §7, without limits): 30 mm / 3 deg — an optional limit, **not
on by default** (``SimOptions.dpm_max_correction`` None): the thesis's own Test One and Test Two ran the
rule's offsets through DPM on its cell (§7.3), and those need corrections of up to 34-38 mm / 4.0-4.1 deg
(measured here, seed 0), above this guess; with it the world clipped the rule to 12-16 mm p95 off its path."""
DPM_MAX_STEP = (1.0e-3, math.radians(0.1))
"""The largest change of the path correction per 8 ms update, (position [m], rotation [rad]). ASSUMPTION:
1 mm / 0.1 deg per cycle = 125 mm/s / 12.5 deg/s, about a third of the arm's Cartesian speed at lay-up."""


def perturbed_robot(
    robot: SerialRobot,
    seed: int = UNCALIBRATED_ROBOT_SEED,
    length_mm: tuple[float, float] = ROBOT_LENGTH_ERROR_MM,
    offset_deg: tuple[float, float] = ROBOT_OFFSET_ERROR_DEG,
) -> SerialRobot:
    """The real arm of an uncalibrated ``robot`` (:class:`kinematics.serial.SerialRobot`): its DH lengths
    ``a_1..a_4, d_1, d_4, d_6`` and every joint's zero offset moved by errors of random sign whose size is
    uniform in ``length_mm`` [mm] / ``offset_deg`` [deg] (ASSUMPTIONS, :data:`ROBOT_LENGTH_ERROR_MM`,
    :data:`ROBOT_OFFSET_ERROR_DEG`), drawn from ``seed``. The wrist stays spherical (the twist angles and the
    zero lengths the closed-form IK needs are kept), limits and the controller map are the model's. A zero
    range gives the model exactly."""
    from dataclasses import replace

    from kinematics.errors import InvalidInputError
    from kinematics.serial import SerialRobot

    for nm, (lo, hi) in (("length_mm", length_mm), ("offset_deg", offset_deg)):
        if not (0.0 <= lo <= hi and math.isfinite(hi)):
            raise InvalidInputError(f"{nm}: expected a range 0 <= low <= high, got ({lo}, {hi})")
    rng = np.random.default_rng(seed)
    P = robot.params

    def draw(n: int, lo: float, hi: float) -> Array:
        return rng.choice((-1.0, 1.0), n) * rng.uniform(lo, hi, n)

    a, d = np.array(P.a, float), np.array(P.d, float)
    dl = draw(7, *length_mm) * 1e-3
    a[:4] += dl[:4]
    d[[0, 3, 5]] += dl[4:]
    off = np.asarray(P.theta_offset, float) + np.radians(draw(6, *offset_deg))
    return SerialRobot(replace(P, a=a, d=d, theta_offset=off, name=f"{P.name}-uncalibrated"))


@dataclass(frozen=True, eq=False)
class Truth:
    """The simulated world where it differs from the corrector's model.

    Attributes:
        name: a label (``"calibrated"``, ``"uncalibrated"``, ...).
        platform: the real platform (a :class:`kinematics.platform.Rss6Platform`), or ``None`` = the model's.
        robot: the real serial arm (a :class:`kinematics.serial.SerialRobot`, e.g. :func:`perturbed_robot`),
            or ``None`` = the model's. Its controller still uses the model for the IK.
        platform_error: ``(6,)`` constant pose error of the real top,
            ``T_real = T_fk(theta) T(platform_error)`` [m, rad] (pose vector, Eq. 5-3).
        blackout: ``(t0, t1)`` [s]: the sensor delivers no frame in that interval, or ``None``.
        serial_feedforward: the real serial servo's velocity feed-forward gain in (0, 1] (1: ideal, the arm
            follows its command one cycle late; ``g < 1`` leaves about ``(1 - g) v tau`` of lag on a moving
            command); :attr:`SimOptions.serial_feedforward`, when given, overrides it.
    """

    name: str = "calibrated"
    platform: Rss6Platform | None = None
    robot: SerialRobot | None = None
    platform_error: tuple[float, ...] = (0.0,) * 6
    blackout: tuple[float, float] | None = None
    serial_feedforward: float = 1.0

    @classmethod
    def calibrated(cls) -> Truth:
        """The world equals the model."""
        return cls("calibrated")

    @classmethod
    def uncalibrated(cls, cell: Cell, robot_seed: int = UNCALIBRATED_ROBOT_SEED) -> Truth:
        """The real platform has the per-leg rod lengths of Table 5-1 and crank radii of Table 5-2 (their
        deviations from the tables' averages added to the model's per-leg values), the model the averages;
        the real serial arm is :func:`perturbed_robot` of the model (``robot_seed``), its servo's
        feed-forward :data:`UNCALIBRATED_SERIAL_FEEDFORWARD` (not ideal)."""
        P = cell.platform.params
        L = np.asarray(TABLE_5_1_L_MM)
        dL = (L - L.mean()) * 1e-3
        rm = [v for v in TABLE_5_2_R_MM if v is not None]
        dr = np.array([0.0 if v is None else (v - float(np.mean(rm))) * 1e-3 for v in TABLE_5_2_R_MM])
        real = type(cell.platform)(
            P.replace(L=np.asarray(P.L) + dL, r=np.asarray(P.r) + dr, name=f"{P.name}-uncalibrated")
        )
        return cls("uncalibrated", platform=real, robot=perturbed_robot(cell.robot, robot_seed),
                   serial_feedforward=UNCALIBRATED_SERIAL_FEEDFORWARD)

    @classmethod
    def named(cls, name: str, cell: Cell) -> Truth:
        """``"calibrated"`` or ``"uncalibrated"``; anything else raises naming the choices."""
        from kinematics.errors import InvalidInputError

        if name == "calibrated":
            return cls.calibrated()
        if name == "uncalibrated":
            return cls.uncalibrated(cell)
        raise InvalidInputError(f"truth: expected 'calibrated' or 'uncalibrated', got {name!r}")


@dataclass(frozen=True)
class SimOptions:
    """Simulation options (SI units).

    Attributes:
        serial_tau, platform_tau, spindle_tau: servo error time constants (per-joint lag) [s].
        platform_feedforward: give the crank servo velocity feed-forward (default False: a plain lag).
        wrist_zone: the Fanuc's wrist stop |J5| <= this [rad].
        noise_std: per-axis target noise of the sensor [m] (``None``: 0.085 mm volumetric / sqrt 3).
        latency_frames, dropout_prob, target_visibility, outlier_prob: sensor settings.
        serial_feedforward: the serial servo's velocity feed-forward gain (``None``, the default: the
            world's, :attr:`Truth.serial_feedforward` — 1 = ideal in the calibrated world, the arm follows its
            interpolated path and the DPM offsets one cycle late, with the lag ``tau`` on any error;
            ASSUMPTION). A gain ``g < 1`` leaves about ``(1 - g) v tau`` of lag on a moving command.
        see_serial: the sensor sees the serial tool frame too (``Measurement.serial_frame``).
        dpm_max_correction, dpm_max_step: the DPM's limits on the correction's size and its change per
            cycle, (position [m], rotation [rad]) norms; ``None``: no limit. Default: no size limit (the
            thesis's own experiments exceed the guess :data:`DPM_MAX_CORRECTION`, which a study can set) and
            the step limit :data:`DPM_MAX_STEP` (ASSUMPTIONS).
        max_cycles: stop after this many cycles (``None``: the plan's length).
        hold_stop_cycles: consecutive cycles of a held serial target (safety supervisor) that stop the run
            (40 ms; assumption).
        settle_s: [s] the cell stands at the plan's first sample this long before the plan starts, the
            corrector and the sensor running (the end of the approach move: a real cell does not start laying
            with an error it has not yet seen). The log, the metrics and the stop time cover the plan only
            (``t = 0`` at its start); the returned corrector (and ``measurements``) run the padded plan.
    """

    serial_tau: float = 0.012
    platform_tau: float = 0.020
    spindle_tau: float = 0.010
    platform_feedforward: bool = False
    wrist_zone: float = WRIST_ZONE
    noise_std: float | None = None
    latency_frames: int = 1
    dropout_prob: float = 0.02
    target_visibility: float = 0.9
    outlier_prob: float = 0.0
    max_cycles: int | None = None
    hold_stop_cycles: int = 5
    settle_s: float = 0.0
    serial_feedforward: float | None = None
    see_serial: bool = True
    dpm_max_correction: tuple[float, float] | None = None
    dpm_max_step: tuple[float, float] | None = DPM_MAX_STEP


@dataclass(frozen=True)
class SimResult:
    """A finished run: the log, its metrics, the stop (``None`` if completed), the corrector used, and (with
    ``record=True``) every :class:`planner.online.Measurement` handed to it, in order — replaying them
    through a fresh corrector of the same policy gives the same commands (the corrector is deterministic)."""

    log: SimLog
    metrics: Metrics
    fault: Fault | None
    corrector: OnlineCorrector
    measurements: list[Measurement] | None = None


def _with_settle(plan: Plan, n: int) -> Plan:
    """``plan`` with its first sample held for ``n`` more cycles before it (time from 0)."""
    from dataclasses import replace as dc_replace

    def pad(a: Array) -> Array:
        return np.concatenate([np.repeat(a[:1], n, axis=0), a])

    return dc_replace(
        plan,
        t=np.arange(plan.n + n) * plan.dt,
        s=pad(plan.s),
        q=pad(plan.q),
        pose=pad(plan.pose),
        phi=pad(plan.phi),
        theta=pad(plan.theta),
        T_mandrel_roller=pad(plan.T_mandrel_roller),
        check=None,
    )


class _Dpm:
    """The Fanuc's Dynamic Path Modification as the simulated controller applies it: the correction received
    (relative to the plan's flange pose ``T_plan (N, 4, 4)``, ``[dp; dw]`` in the robot base) limited in size
    (``max_correction``) and in change per cycle (``max_step``), as (position [m], rotation [rad]) norms."""

    def __init__(
        self,
        T_plan: Array,
        c0: Array,
        max_correction: tuple[float, float] | None,
        max_step: tuple[float, float] | None,
    ) -> None:
        self.T_plan = T_plan
        self.c = np.array(c0, float)
        self.max_correction, self.max_step = max_correction, max_step

    def apply(self, cmd: Command) -> tuple[Array, bool]:
        """The flange target the arm follows for ``cmd`` and whether the DPM clipped its correction."""
        c = np.array(cmd.correction, float)
        clipped = False
        for lim, ref in ((self.max_step, self.c), (self.max_correction, None)):
            if lim is None:
                continue
            for sl, m in ((slice(0, 3), lim[0]), (slice(3, 6), lim[1])):
                d = c[sl] - (0.0 if ref is None else ref[sl])
                nd = float(np.linalg.norm(d))
                if nd > m * (1.0 + 1e-9):
                    c[sl] = (0.0 if ref is None else ref[sl]) + d * (m / nd)
                    clipped = True
        self.c = c
        if not clipped:
            return cmd.T_robot_flange, False
        Tp = self.T_plan[cmd.k]
        T = np.eye(4)
        T[:3, :3] = so3_exp(c[3:]) @ Tp[:3, :3]
        T[:3, 3] = Tp[:3, 3] + c[:3]
        return T, True


def default_sensor(seed: int, options: SimOptions) -> PhotogrammetrySensor:
    """The C-Track model with the options' noise, latency and dropouts, seeded."""
    return PhotogrammetrySensor(
        noise_std=DEFAULT_NOISE_STD if options.noise_std is None else options.noise_std,
        latency_frames=options.latency_frames,
        dropout_prob=options.dropout_prob,
        target_visibility=options.target_visibility,
        outlier_prob=options.outlier_prob,
        seed=seed,
    )


def simulate(
    cell: Cell,
    plan: Plan,
    policy: Policy,
    *,
    seed: int = 0,
    options: SimOptions | None = None,
    sensor: PhotogrammetrySensor | None = None,
    corrector: OnlineCorrector | None = None,
    record: bool = False,
    truth: Truth | str | None = None,
) -> SimResult:
    """Run ``plan`` on the simulated ``cell`` with ``policy`` (or a ready ``corrector``) in the world
    ``truth`` (a :class:`Truth`, its name, or ``None`` = calibrated); see the module docstring. Returns a
    :class:`SimResult` (with the measurements if ``record``)."""
    from planner.online import Measurement, OnlineCorrector, Status
    from planner.online.policy import PlanData

    opt = options or SimOptions()
    dt = plan.dt
    n_settle = int(round(opt.settle_s / dt)) if opt.settle_s > 0 else 0
    if n_settle and corrector is None:
        course, plan = plan, _with_settle(plan, n_settle)
    else:
        course, n_settle = plan, 0
    corr = corrector if corrector is not None else OnlineCorrector(cell, plan, policy)
    corr.reset()
    sensor = sensor if sensor is not None else default_sensor(seed, opt)
    sensor.reset()
    robot, platform = cell.robot, cell.platform
    P = platform.params
    if truth is None or isinstance(truth, str):
        truth = Truth.named(truth or "calibrated", cell)
    real = truth.platform if truth.platform is not None else platform
    real_robot = truth.robot if truth.robot is not None else robot
    T_fr = np.asarray(cell.T_flange_roller, float)
    T_wr = np.asarray(cell.T_world_robot, float)
    T_pr = inv_T(cell.T_world_platform) @ T_wr
    T_err = T_from_pose(np.asarray(truth.platform_error, float))
    err_free = not np.any(truth.platform_error)

    def real_pose(theta_now: Array, guess: Array) -> tuple[Array, Array]:
        """(the real fk pose (the next guess), the real top's pose with the error)."""
        fk = real.fk(theta_now, guess=guess)
        return fk, (fk if err_free else pose_from_T(T_from_pose(fk) @ T_err))

    ff = truth.serial_feedforward if opt.serial_feedforward is None else opt.serial_feedforward
    serial = SerialController(robot, dt, opt.serial_tau, opt.wrist_zone, feedforward=ff)
    dpm = _Dpm(
        PlanData.build(cell, plan).T_robot_flange,
        corr.last.correction,
        opt.dpm_max_correction,
        opt.dpm_max_step,
    )
    pair = opt.see_serial and hasattr(sensor, "measure_pair")
    pservo = JointServo(
        opt.platform_tau,
        np.full(6, P.velocity),
        np.full(6, P.acceleration),
        dt,
        feedforward=opt.platform_feedforward,
    )
    sservo = JointServo(opt.spindle_tau, [cell.spindle.velocity], [cell.spindle.acceleration], dt)
    n = plan.n if opt.max_cycles is None else min(plan.n, int(opt.max_cycles) + n_settle)
    q = plan.q[0].copy()
    theta = platform.ik(plan.pose[0])
    pose_fk, pose = real_pose(theta, plan.pose[0].copy())
    phi = float(plan.phi[0])
    serial.reset(q)
    pservo.reset(theta)
    sservo.reset([phi])
    log = SimLog(n)
    psi = plan.T_mandrel_roller
    T_wp = cell.T_world_platform

    def log_cycle(k: int, J_cmd: Array, pose_cmd: Array, cmd: Command | None) -> None:
        log.t[k] = plan.t[k]
        log.J[k] = robot.controller_from_dh(q)
        log.J_cmd[k] = J_cmd
        log.J_plan[k] = robot.controller_from_dh(plan.q[k])
        log.pose[k] = pose
        log.pose_cmd[k] = pose_cmd
        log.pose_plan[k] = plan.pose[k]
        log.theta[k] = theta
        log.phi[k] = phi
        if truth.robot is None:
            log.rel_err[k] = pose_error(cell.roller_in_mandrel(q, pose, phi), psi[k])
        else:  # the real arm's roller on the real mandrel
            T = inv_T(cell.T_platform_mandrel(pose, phi)) @ T_pr @ real_robot.fk(q) @ T_fr
            log.rel_err[k] = pose_error(T, psi[k])
        log.correction_applied[k] = dpm.c
        if cmd is not None:
            log.correction[k] = cmd.correction
            log.status[k] = int(cmd.status)
            log.trigger[k] = cmd.trigger
        log.length = k + 1

    log_cycle(0, robot.controller_from_dh(q), pose, None)
    recorded: list[Measurement] | None = [] if record else None
    fault = None
    held = 0
    for k in range(n - 1):
        t = k * dt
        T_top = T_wp @ T_from_pose(pose)
        if pair:
            frame, sframe = sensor.measure_pair(t, T_top, T_wr @ real_robot.fk(q) @ T_fr)
        else:
            frame, sframe = sensor.measure(t, T_top), None
        if truth.blackout is not None and truth.blackout[0] <= t < truth.blackout[1]:
            frame = sframe = None
        log.sensor_ok[k] = frame is not None
        m = Measurement(t, q.copy(), phi, theta.copy(), frame, sframe)
        if recorded is not None:
            recorded.append(m)
        c0 = time.thread_time()
        t0 = time.perf_counter()
        cmd = corr.step(m)
        t1 = time.perf_counter()
        log.step_cpu_us[k] = (time.thread_time() - c0) * 1e6
        log.step_us[k] = (t1 - t0) * 1e6
        T_target, clipped = dpm.apply(cmd)
        log.dpm_clipped[k + 1] = clipped
        q = serial.step(T_target, t + dt)
        theta = np.clip(pservo.step(cmd.platform_theta), -P.theta_limit, P.theta_limit)
        pose_fk, pose = real_pose(theta, pose_fk)
        phi = float(sservo.step([plan.phi[k + 1]])[0])
        J_cmd = robot.controller_from_dh(serial.q) if serial.stopped else log.J[k]
        log_cycle(k + 1, J_cmd, cmd.platform_pose, cmd)
        if serial.stopped:
            fault = serial.fault
            break
        reason = (cmd.info or {}).get("reason", "") if cmd.status == Status.HOLD else ""
        held = held + 1 if reason.startswith("serial:") else 0
        if held >= opt.hold_stop_cycles:
            check = reason.split(";")[0].split(":", 1)[1].strip()
            Jn = robot.controller_from_dh(q)
            kind = {"wrist": "wrist_singularity", "serial_unreachable": "unreachable"}.get(check, check)
            joint = (
                5
                if check == "wrist"
                else (
                    int(np.argmin(np.minimum(Jn - robot.limits.lower, robot.limits.upper - Jn))) + 1
                    if check == "joint_limit"
                    else None
                )
            )
            fault = Fault(
                float(t + dt), kind, joint, float(Jn[joint - 1]) if joint else math.nan, "supervisor"
            )
            break
    completed = fault is None and log.length == plan.n
    if n_settle:
        log = log.tail(n_settle)
        if fault is not None:
            fault = replace(fault, t=fault.t - n_settle * dt)
        plan = course
    metrics = log.metrics(
        completed, None if fault is None else fault.t, None if fault is None else fault.kind
    )
    return SimResult(log, metrics, fault, corr, recorded)
