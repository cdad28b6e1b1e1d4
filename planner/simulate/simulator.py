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

A run is deterministic for a given ``seed`` (the sensor's random stream is the only randomness).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from kinematics.tracking import PhotogrammetrySensor
from kinematics.transforms import T_from_pose, pose_error

from .log import Metrics, SimLog
from .servo import WRIST_ZONE, Fault, JointServo, SerialController

Array = np.ndarray

__all__ = ["SimOptions", "SimResult", "default_sensor", "simulate"]


@dataclass(frozen=True)
class SimOptions:
    """Simulation options (SI units).

    Attributes:
        serial_tau, platform_tau, spindle_tau: servo error time constants (per-joint lag) [s].
        platform_feedforward: give the crank servo velocity feed-forward (default False: a plain lag).
        wrist_zone: the Fanuc's wrist stop |J5| <= this [rad].
        noise_std: per-axis target noise of the sensor [m] (``None``: 0.085 mm volumetric / sqrt 3).
        latency_frames, dropout_prob, target_visibility, outlier_prob: sensor settings.
        max_cycles: stop after this many cycles (``None``: the plan's length).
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


@dataclass(frozen=True)
class SimResult:
    """A finished run: the log, its metrics, the stop (``None`` if completed), the corrector used, and (with
    ``record=True``) every :class:`planner.online.Measurement` handed to it, in order — replaying them
    through a fresh corrector of the same policy gives the same commands (the corrector is deterministic)."""

    log: SimLog
    metrics: Metrics
    fault: Fault | None
    corrector: object
    measurements: list | None = None


def default_sensor(seed: int, options: SimOptions) -> PhotogrammetrySensor:
    """The C-Track model with the options' noise, latency and dropouts, seeded."""
    kw = {} if options.noise_std is None else {"noise_std": options.noise_std}
    return PhotogrammetrySensor(latency_frames=options.latency_frames, dropout_prob=options.dropout_prob,
                                target_visibility=options.target_visibility, outlier_prob=options.outlier_prob,
                                seed=seed, **kw)


def simulate(cell, plan, policy, *, seed: int = 0, options: SimOptions | None = None, sensor=None,
             corrector=None, record: bool = False) -> SimResult:
    """Run ``plan`` on the simulated ``cell`` with ``policy`` (or a ready ``corrector``); see the module
    docstring. Returns a :class:`SimResult` (with the measurements if ``record``)."""
    from planner.online import Measurement, OnlineCorrector

    opt = options or SimOptions()
    dt = plan.dt
    corr = corrector if corrector is not None else OnlineCorrector(cell, plan, policy)
    corr.reset()
    sensor = sensor if sensor is not None else default_sensor(seed, opt)
    sensor.reset()
    robot, platform = cell.robot, cell.platform
    P = platform.params
    serial = SerialController(robot, dt, opt.serial_tau, opt.wrist_zone)
    pservo = JointServo(opt.platform_tau, np.full(6, P.velocity), np.full(6, P.acceleration), dt,
                        feedforward=opt.platform_feedforward)
    sservo = JointServo(opt.spindle_tau, [cell.spindle.velocity], [cell.spindle.acceleration], dt)
    n = plan.n if opt.max_cycles is None else min(plan.n, int(opt.max_cycles))
    q = plan.q[0].copy()
    pose = plan.pose[0].copy()
    theta = platform.ik(pose)
    phi = float(plan.phi[0])
    serial.reset(q)
    pservo.reset(theta)
    sservo.reset([phi])
    log = SimLog(n)
    psi = plan.T_mandrel_roller
    T_wp = cell.T_world_platform

    def record(k: int, J_cmd: Array, pose_cmd: Array, cmd) -> None:
        log.t[k] = plan.t[k]
        log.J[k] = robot.controller_from_dh(q)
        log.J_cmd[k] = J_cmd
        log.J_plan[k] = robot.controller_from_dh(plan.q[k])
        log.pose[k] = pose
        log.pose_cmd[k] = pose_cmd
        log.pose_plan[k] = plan.pose[k]
        log.theta[k] = theta
        log.phi[k] = phi
        log.rel_err[k] = pose_error(cell.roller_in_mandrel(q, pose, phi), psi[k])
        if cmd is not None:
            log.correction[k] = cmd.correction
            log.status[k] = int(cmd.status)
            log.trigger[k] = cmd.trigger
        log.length = k + 1

    record(0, robot.controller_from_dh(q), pose, None)
    recorded: list | None = [] if record else None
    fault = None
    for k in range(n - 1):
        t = k * dt
        frame = sensor.measure(t, T_wp @ T_from_pose(pose))
        log.sensor_ok[k] = frame is not None
        m = Measurement(t, q.copy(), phi, theta.copy(), frame)
        if recorded is not None:
            recorded.append(m)
        c0 = time.thread_time()
        t0 = time.perf_counter()
        cmd = corr.step(m)
        t1 = time.perf_counter()
        log.step_cpu_us[k] = (time.thread_time() - c0) * 1e6
        log.step_us[k] = (t1 - t0) * 1e6
        q = serial.step(cmd.T_robot_flange, t + dt)
        theta = np.clip(pservo.step(cmd.platform_theta), -P.theta_limit, P.theta_limit)
        pose = platform.fk(theta, guess=pose)
        phi = float(sservo.step([plan.phi[k + 1]])[0])
        J_cmd = robot.controller_from_dh(serial.q) if serial.stopped else log.J[k]
        record(k + 1, J_cmd, cmd.platform_pose, cmd)
        if serial.stopped:
            fault = serial.fault
            break
    completed = fault is None and log.length == plan.n
    metrics = log.metrics(completed, None if fault is None else fault.t, None if fault is None else fault.kind)
    return SimResult(log, metrics, fault, corr, recorded)
