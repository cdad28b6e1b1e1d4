"""Online offsets as one small QP per cycle (OSQP), assembled from task and limit objects (mink style).

One module each: :mod:`.context` (the per-cycle linearisation), :mod:`.tasks` (costs), :mod:`.limits` (rows),
:mod:`.problem` (the OSQP wrapper, the only place that touches OSQP), :mod:`.reference` (the avoidance
reference), :mod:`.policy` (:class:`QpOffsets`), :mod:`.kernel` (the linearisation and the fill of
``q, l, u, Ax`` compiled with numba; the task/limit classes and :meth:`QpOffsets.linearise_reference` stay
the definitions, the kernels are tested equal to them).

Decision variables ``x = [dq (6); dp (6)]``: the increments of the serial DH joints and of the platform
pose over the next cycle. With the cell linearised at the commanded state (the serial joints ``q`` last
commanded — the supervisor's, which the serial tool bias and the joint-rate check are relative to; the
encoders lag them by the servo's lag —, the platform pose estimate ``p`` = the learnt bias on the pose last
commanded, the spindle encoder ``phi``)::

    min  sum_tasks ||.||^2
    s.t. J_q dq + J_p dp = e                      relative pose (Eq. 6-6 with eps -> 0; hard equality)
         l <= A_limits x <= u                      joint box with margins and rates, wrist / elbow /
                                                   shoulder margins, crank range and rates, pose rates

where ``e = pose_error(T_mandrel_roller(q, p, phi), psi(k+1))`` minus the spindle's planned step and
``[J_q J_p]`` the first 12 columns of :meth:`kinematics.cell.Cell.roller_jacobian`, both rotated from the
mandrel's into the platform base's axes (the same equality, no rotation of the Jacobian blocks needed); the
serial columns come from pinocchio (the robot's model with a roller frame), tested equal to the cell's.

Tasks (objective): :class:`PlanTrackingTask` (the serial joints follow a reference built once from the offline
plan, :func:`avoidance_reference`), :class:`PlatformHomeTask` (small excursion from the plan's platform pose),
:class:`PlatformRateTask` (platform rates near the plan's, smooth). Limits (rows): :class:`RelativePoseLimit`
(the equality), :class:`SerialBoxLimit` (Table 4-1 box with margins, rate limits, and the wrist margin ``s (J5
+ dJ5) >= m`` with ``s`` the branch sign), :class:`ElbowLimit`, :class:`ShoulderLimit`,
:class:`CrankRangeLimit` and :class:`CrankRateLimit` (crank range with margin, crank rates and accelerations
through ``d theta / d pose``; within ±0.9948 rad the platform is free of singularities, §4.3.1, so the range
is also its conditioning margin), :class:`PlatformBoxLimit` (pose-axis rates and rate changes of the mover;
jerk is ruckig's).

The sparsity is fixed: :func:`build_qp` lays out the rows once, OSQP is set up once, and each cycle only
``q``, ``l``, ``u`` and the values of the state-dependent blocks (``Ax``) are updated, warm-started from the
previous solution. Before OSQP, each cycle computes the cost's minimiser subject to the equality alone (the
slacks at zero; the cost's Hessian is diagonal, so this is one 6 x 6 Cholesky solve,
:meth:`QpProblem.interior`): when it holds every other row it *is* the QP's exact optimum, and OSQP is not
called (on the thesis's courses ~94-99.7 % of cycles; the margins bind only near a limit). OSQP, warm-started
from the last such optimum, solves the others. The problem's equilibration (OSQP's Ruiz scaling) is computed
once at set-up and applied in the compiled fill; OSQP's own scaling is off (it would redo it on every matrix
update). The crank range rows are braking-aware (:class:`CrankRangeLimit`: a crank may approach its margin
only as fast as it can still stop before it), and the rate rows are relative to the platform step really
commanded (the mover's, jerk-limited), not to the QP's own last step. Margin rows are soft, one exact L1 slack
each (its side chosen per cycle, see :class:`QpProblem`: 32 columns and 64 rows; with a slack pair per soft
row it was 52 and 84); physical rate rows are hard. Settings are fixed (no adaptive rho, no polishing, an
iteration budget ``max_iter``) so the run time cannot drift and the result is deterministic. A failed solve
(infeasible, or not solved within the budget, or "solved inaccurate" with a row violated) is reported
(``ok=False``) and the policy falls back to its last platform rate, decaying; the corrector still shapes and
checks that command.

**Reference (set up once).** The plan itself wherever it keeps the QP's margins (every NLP plan). Where the
plan passes a joint's box the reference is the plan softly clamped inside it. Where the plan's wrist comes
near the J5 = 0 pole the reference goes *around* it: in the plane of the wrist's tilt ``P = q5 (cos q4, sin
q4)`` the plan's path is pushed out of a disc of radius ``r_detour`` (radially if it comes back on the same
side, sideways if it crosses — then q4 swings by pi and q6 the other way, ``q4 + q6`` kept, on the side that
keeps J4/J6 inside their limits). A rotation about joint 5's axis alone (the thesis's rule) can only shift q5,
so it cannot avoid a crossing; the sideways detour is made possible by the platform's other rotations, which
the equality supplies.
"""

from .context import NX, QpContext
from .limits import (
    CrankRangeLimit,
    CrankRateLimit,
    ElbowLimit,
                     Limit,
    PlatformBoxLimit,
    RelativePoseLimit,
    SerialBoxLimit,
    SerialRateLimit,
    ShoulderLimit,
    TangencyLimit,
)
from .policy import QpOffsets, QpOptions
from .problem import QpProblem, build_qp
from .reference import avoidance_reference
from .tasks import PlanTrackingTask, PlatformHomeTask, PlatformRateTask, Task

__all__ = ["NX", "CrankRangeLimit", "CrankRateLimit", "ElbowLimit", "Limit", "PlanTrackingTask",
           "PlatformBoxLimit", "PlatformHomeTask", "PlatformRateTask", "QpContext", "QpOffsets", "QpProblem",
           "QpOptions", "RelativePoseLimit", "SerialBoxLimit", "SerialRateLimit", "ShoulderLimit",
           "TangencyLimit", "Task", "avoidance_reference", "build_qp"]
