"""Per-pose feasibility of a job with the exact backward transform, with reasons.

:func:`check` solves every pose target of a job (``(N, 4, 4)`` ``tcp2base``, see
:func:`cellplace.job.tcp_targets`) with :func:`cellplace.kinematics.ik` and keeps
the branch of one configuration. Everything is vectorised over the N poses;
only the human-readable reasons are formatted per pose (lazily).

A pose is

* **reachable** when the branch is not OUT_OF_REACH (WCP inside the mathematical
  workspace); otherwise ``v`` (m) is the virtual-axis value the arm lacks (+ =
  too far, - = too close) and ``lateral`` (m) what even the virtual axis cannot
  take up;
* **within limits** when every joint lies in ``[lower, upper]`` (to
  :data:`LIMIT_TOL`). For unreachable poses ``q`` is the virtual robot's
  stretched/folded solution and the limit flags refer to it; the records for files
  and screens (:func:`csv_rows`, :func:`cellplace.documents.pose_records`) therefore
  give those joints as ``q_virtual`` and ``within_limits`` as empty / null, never
  as the robot's solution;
* **feasible** when reachable and within limits.

Singularity proximity, all ``(N,)``, dimensionless or m:

* ``wrist`` = ``|sin theta5|`` (DH angle of joint 5; 0 = axes 4 and 6 aligned);
* ``shoulder`` = distance (m) of the target's WCP (``tcp2base @ inv(tool)``
  moved back along the wrist to the wrist centre) from axis 1 measured in the
  arm plane, ``sqrt(R^2 - e^2)`` with R the distance to axis 1 and e the lateral
  offset (0 = shoulder singularity); measured on the target, not on the arm, so
  that an out-of-reach pose reports where its WCP really is;
* ``elbow_bend`` = angle (rad) between the stretched arm and the actual one at the
  elbow, ``acos((r^2 - a2^2 - L3^2) / (2 |a2| L3))`` with r the shoulder-WCP
  distance in the arm plane and ``L3 = hypot(a3, d4)``: 0 = stretched, pi =
  folded; ``elbow`` = ``|sin elbow_bend|`` (0 = elbow singularity).

Manipulability from :func:`cellplace.kinematics.jacobian` with the characteristic
length ``robot.reach``: Yoshikawa's ``sqrt(det(J J^T))`` and the inverse
condition number ``sigma_min / sigma_max``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from . import continuity as ct
from . import kinematics as kin
from . import robot as robot_module
from . import transforms as tf
from .job import Job, tcp_targets
from .robot import link_frames
from .units import DEG, MM

__all__ = [
    "csv_columns",
    "LIMIT_TOL",
    "NEAR_SINGULAR_ANGLE",
    "NEAR_SINGULAR_SHOULDER",
    "CSV_BLOCK",
    "CSV_COLUMNS",
    "CheckResult",
    "check",
    "csv_rows",
    "iter_csv_rows",
    "tolerance_problem",
    "with_tolerance",
    "verify",
]

#: joint values this far (rad) beyond a limit still count as within it
LIMIT_TOL = robot_module.LIMIT_TOL
#: poses within this angle (rad) of a wrist or elbow singularity get a "near singular" note
NEAR_SINGULAR_ANGLE = 5.0 * DEG
#: poses with the WCP this close (m) to axis 1 get a "near singular" note
NEAR_SINGULAR_SHOULDER = 20.0 * MM


@dataclass(eq=False)
class CheckResult:
    """Per-pose results of :func:`check`; N poses in the job's order (pose n = position * O + operation).

    Arrays: ``index`` (N, 2) int grid indices (0-based), ``operation`` (N,) int;
    ``tcp2base`` (N, 4, 4) targets (m); ``q`` (N, 6) joints of the chosen branch
    (rad, controller convention, wrapped into the limits where possible);
    ``status`` (N,) SOLVED / SINGULAR / OUT_OF_REACH; ``singular`` (N,) bits;
    ``v``, ``lateral`` (N,) m; ``reachable``, ``within_limits``, ``feasible`` (N,)
    bool; ``beyond`` (N, 6) bool; ``excess`` (N, 6) rad beyond the limit (0 inside);
    ``margin`` (N, 6) rad to the nearer limit (negative beyond it);
    ``margin_min`` (N,) rad and ``margin_joint`` (N,) int 0-based: the smallest
    margin and its joint (all joints, full-circle ones included: they can sit at a stop); ``wrist``, ``elbow`` (N,) sines, ``elbow_bend`` (N,) rad,
    ``shoulder`` (N,) m; ``yoshikawa``, ``inv_condition`` (N,).

    ``q`` is the *charted* value (:func:`cellplace.continuity.chart`): on a joint whose
    range is 360 deg or more, of the in-limit 2*pi-equivalents the one a continuous
    motion along the visiting order reaches (what the controller shows there), not the
    solver's choice in (-180, 180]; ``q_solver`` keeps the solver's values. The two
    differ by whole turns on wide joints only. ``motion``: the
    :class:`cellplace.continuity.Continuity` of the pose set (wraps, wrist flips, joint
    travel along the visiting order and between grid neighbours); ``motion_required``:
    whether a break makes the result infeasible (the job's ``optimize: continuity``).
    """

    job: Job
    configuration: int
    box2world: np.ndarray
    tcp2base: np.ndarray
    index: np.ndarray
    operation: np.ndarray
    q: np.ndarray
    status: np.ndarray
    singular: np.ndarray
    v: np.ndarray
    lateral: np.ndarray
    reachable: np.ndarray
    within_limits: np.ndarray
    beyond: np.ndarray
    excess: np.ndarray
    margin: np.ndarray
    margin_min: np.ndarray
    margin_joint: np.ndarray
    wrist: np.ndarray
    shoulder: np.ndarray
    elbow_bend: np.ndarray
    yoshikawa: np.ndarray
    inv_condition: np.ndarray
    feasible: np.ndarray
    #: (N,) rad, the rotation about the TCP z chosen per pose (operations with ``tool_axis``),
    #: or None when no operation has one: the joints ``q`` reach ``tcp2base @ Rz(tool_axis)``
    tool_axis: np.ndarray | None = None
    #: the cell constraints' exact slacks (m; ``optimize:`` ``table``, ``keepout``, ``floor``):
    #: ``table``, ``keepout`` of the box (floats), ``elbow``, ``wcp`` (N,); None without them
    cell: dict | None = None
    q_solver: np.ndarray | None = None
    motion: ct.Continuity | None = None
    motion_required: bool = False
    #: the placement tolerance at this frame (:func:`with_tolerance`; None until computed), the
    #: fields of an ``optimize`` result (:class:`cellplace.optimize.Result`): ``tolerance`` the
    #: uniform tolerance held (:class:`~cellplace.optimize.tolerance.HeldTolerance`),
    #: ``tolerance_requested`` the job's ``optimize.tolerance`` (6,) (m, rad) and
    #: ``tolerance_check`` its verification (:class:`~cellplace.optimize.tolerance.ToleranceCheck`)
    tolerance: object = None
    tolerance_requested: np.ndarray | None = None
    tolerance_check: object = None

    @property
    def n(self):
        return int(self.feasible.shape[0])

    @property
    def n_feasible(self):
        return int(np.count_nonzero(self.feasible))

    @property
    def all_feasible(self):
        return bool(np.all(self.feasible))

    @property
    def continuous(self):
        """Whether the poses form one motion (no wrap, no wrist flip; True without a motion record)."""
        return self.motion is None or self.motion.continuous

    @property
    def tolerant(self):
        """With a requested tolerance verified (:func:`with_tolerance`): whether it is held
        (the exact check at the corners and samples of the requested errors); else None."""
        if self.tolerance_requested is None:
            return None
        return bool(self.tolerance_check is not None and self.tolerance_check.held)

    @property
    def ok(self):
        """The verdict of ``cellplace check``: every pose feasible, if the job requires it
        (``optimize: continuity``) one motion and, once :func:`with_tolerance` has verified a
        requested ``optimize: tolerance``, that tolerance held."""
        return self.all_feasible and (self.continuous or not self.motion_required) and self.tolerant is not False

    def motion_summary(self, max_items=3):
        """One line on the motion: ``one motion: largest step 4.1° (joint 3)`` or its breaks."""
        m = self.motion
        if m is None:
            return ""
        if m.continuous:
            travel = np.concatenate([m.step_travel, m.pair_travel]) if m.step_travel.size else m.pair_travel
            if travel.size == 0:
                return "one motion"
            close = _close_travel(self)
            j = int(np.argmax(close.max(axis=0))) if close.size else 0
            big = close[:, j].max() if close.size else 0.0
            return f"one motion: largest move between neighbours {big / DEG:.1f}° (joint {j + 1})"
        what = (
            "motion breaks"
            if self.motion_required
            else "motion breaks (warning only: continuity is off for this job; optimize: continuity: true makes them fail)"
        )
        items = m.reasons[:max_items]
        more = f"; and {len(m.reasons) - max_items} more" if len(m.reasons) > max_items else ""
        return f"{len(m.reasons)} {what}: {'; '.join(items)}{more}"

    @property
    def elbow(self):
        """``|sin elbow_bend|`` (N,): 0 with the arm stretched or folded."""
        return np.abs(np.sin(self.elbow_bend))

    @property
    def configuration_name(self):
        return kin.CONFIG_NAMES[self.configuration]

    def label(self, i):
        """``(k,l)`` of pose ``i``, followed by the operation's name when the job has several."""
        k, m = self.index[i]
        text = f"({k},{m})"
        if len(self.job.operation_names) > 1:
            text += f" {self.job.operation_names[self.operation[i]]}"
        return text

    @functools.cached_property
    def reasons(self):
        """Per pose a list of strings: why it is infeasible, then singularity notes."""
        return _reasons(self)

    def worst_margin_pose(self):
        """The pose (int) with the smallest joint-limit margin among the poses in reach, or None.

        Poses out of reach have no joint solution, so no margin: they never count.
        """
        reach = np.flatnonzero(self.reachable)
        if reach.size == 0:
            return None
        return int(reach[np.argmin(self.margin_min[reach])])

    def order(self):
        """Pose indices (N,) with the infeasible poses first, otherwise in job order."""
        return np.argsort(self.feasible, kind="stable")

    def summary(self, max_items=5):
        """One line: ``28/30 poses feasible: (4,5) joint 5 beyond +120° by 7.3°; ...``."""
        head = f"{self.n_feasible}/{self.n} poses feasible"
        bad = np.flatnonzero(~self.feasible)
        if bad.size == 0:
            i = int(np.argmin(self.margin_min))
            return f"{head}; smallest margin {self.margin_min[i] / DEG:.1f}° (joint {self.margin_joint[i] + 1} at {self.label(i)})"
        items = []
        for i in bad[:max_items]:
            why = [r for r in self.reasons[i] if not r.startswith(("singular", "near singular"))]
            items.append(f"{self.label(i)} {', '.join(why)}")
        more = f"; and {bad.size - max_items} more" if bad.size > max_items else ""
        return f"{head}: {'; '.join(items)}{more}"


def check(job, box2world=None, configuration=None):
    """Check every pose of ``job`` with the box at ``box2world`` (4, 4; default C0) -> :class:`CheckResult`.

    ``configuration`` (0..7, default the job's) selects the branch of the exact
    backward transform.
    """
    robot = job.robot
    box2world = job.box2world if box2world is None else np.asarray(box2world, dtype=float).reshape(4, 4)
    s = job.configuration if configuration is None else kin.parse_config(configuration)
    targets = tcp_targets(job, box2world)  # (N, 4, 4)
    psi = _tool_angles(job, targets, s)  # an off-axis tool_axis: the angles first, then the transform
    turned = targets if psi is None else _turned(targets, psi)  # the TCP frames the joints reach
    res = kin.ik(robot, turned, job.tool)
    q = res.q[:, s, :]
    q, tool_axis = _tool_axis(job, q) if psi is None else (q, psi)
    theta = robot.theta_from_q(q)  # DH angles (N, 6)
    status = res.status[:, s]
    v = res.v[:, s]
    lateral = res.lateral[:, s]
    reachable = status != kin.OUT_OF_REACH

    lower, upper = robot.lower, robot.upper
    excess = np.maximum(np.maximum(lower - q, q - upper), 0.0)
    beyond = excess > LIMIT_TOL
    excess = np.where(beyond, excess, 0.0)
    within = ~np.any(beyond, axis=-1)
    margin = np.minimum(q - lower, upper - q)
    margin_min, margin_joint = robot.worst_margin(q)

    wrist, _, bend, yoshikawa, inv_cond = _pose_measures(robot, q, theta, job.tool)
    shoulder = target_shoulder_distance(robot, turned, job.tool)
    cell, cell_ok = _cell(job, box2world, theta, turned)  # the wrist centres of the turned targets
    # one motion: the joint values charted continuously along the visiting order
    motion = ct.continuity(q, lower, upper, job.index, job.operation, job.operation_names, wrist)
    q_solver = q
    q = np.where(motion.within, motion.q, q)  # whole turns on wide joints only
    margin = np.minimum(q - lower, upper - q)
    margin_min, margin_joint = robot.worst_margin(q)

    return CheckResult(
        job=job,
        configuration=s,
        box2world=box2world,
        tcp2base=targets,
        index=job.index,
        operation=job.operation,
        q=q,
        status=status,
        singular=res.singular[:, s],
        v=v,
        lateral=lateral,
        reachable=reachable,
        within_limits=within,
        beyond=beyond,
        excess=excess,
        margin=margin,
        margin_min=margin_min,
        margin_joint=margin_joint,
        wrist=wrist,
        shoulder=shoulder,
        elbow_bend=bend,
        yoshikawa=yoshikawa,
        inv_condition=inv_cond,
        feasible=reachable & within & cell_ok,
        tool_axis=tool_axis,
        cell=cell,
        q_solver=q_solver,
        motion=motion,
        motion_required=bool(getattr(job.optimize, "continuity", True)),
    )


def tolerance_problem(job, box2world, configuration):
    """``(problem, x)``: the :class:`~cellplace.optimize.Problem` of ``job``
    (:func:`~cellplace.optimize.problem_from_job`, in ``configuration``) with C0 at ``box2world``
    (its six parameters from the matrix, as ``optimize`` reads a job's ``frame``) and no bounds,
    and ``x`` the variables of that frame: what ``optimize`` checks the tolerance of its result
    with (min_margin, design keys, cell constraints, and the motion with continuity on)."""
    import dataclasses

    from .optimize.core import problem_from_job

    problem = problem_from_job(job, configuration)
    xyz, abc = tf.xyzabc_from_frame(np.asarray(box2world, dtype=float))
    free = np.tile([-np.inf, np.inf], (len(problem.var), 1))  # the frame as it is, never clipped
    problem = dataclasses.replace(problem, p0=np.concatenate([xyz, abc]), bounds=free)
    return problem, problem.start()


@dataclass(frozen=True)
class _NotChecked:
    """The held tolerance of a frame that does not pass ``check`` (:func:`with_tolerance`): 0,
    known without an exact check of moved frames (the record of
    :class:`~cellplace.optimize.tolerance.HeldTolerance`, ``failure`` None: the failing poses
    are ``check``'s own; ``skipped`` says so)."""

    held: float = 0.0
    beyond: float = 0.0
    failure: dict | None = None
    checks: int = 0
    #: rad per m: cellplace.optimize.tolerance.RATIO (0.1 deg per mm; a test compares the two)
    ratio: float = np.pi / 1.8
    n_frames: int = 0
    skipped: bool = True

    @property
    def held_angle(self) -> float:
        return 0.0


#: the held tolerance of a frame that does not check
NOT_CHECKED = _NotChecked()


def with_tolerance(checked, held=True):
    """``checked`` (a :class:`CheckResult`) with its placement tolerance, as ``optimize``
    reports that of its result (:mod:`cellplace.optimize.tolerance`, the same functions at the
    same frame and configuration): ``tolerance``, the uniform tolerance held
    (:func:`~cellplace.optimize.tolerance.held_tolerance`, bisection with the exact check), and
    with the job's ``optimize: tolerance`` its verification at the 64 corners and 64 seeded
    samples (:func:`~cellplace.optimize.tolerance.check_tolerance`): not held, the check is not
    ``ok``. ``held=False`` (``check --no-tolerance``) leaves the bisection out unless a requested
    tolerance is not held (its cause names what the frame holds). A frame that does not pass the
    check (and no requested tolerance) holds 0 without more checks (:data:`NOT_CHECKED`)."""
    job = checked.job
    requested = job.optimize.tolerance
    if requested is None and not checked.ok:  # every box of errors contains the frame itself
        if held:
            checked.tolerance = NOT_CHECKED
        return checked  # (the optimize package not even imported: check's start-up stays light)
    if requested is None and not held:
        return checked
    from .optimize.tolerance import check_tolerance, held_tolerance

    problem, x = tolerance_problem(job, checked.box2world, checked.configuration)
    if requested is not None:
        checked.tolerance_requested = np.array(requested, dtype=float)
        checked.tolerance_check = check_tolerance(problem, x, checked.tolerance_requested)
    if held or checked.tolerant is False:
        checked.tolerance = held_tolerance(problem, x)
    return checked


def _cell(job, box2world, theta, targets):
    """The exact cell slacks (:meth:`cellplace.optimize.keepout.CellLimits.slacks`, m) and
    ``(N,)`` bool: the box inside the table and outside the keep-out (for every pose alike),
    elbow and WCP above the floor clearance (per pose); to 1e-9 m."""
    if not job.optimize.has_cell_limits:
        return None, np.ones(theta.shape[0], dtype=bool)
    from .optimize.core import cell_limits

    limits = cell_limits(job)
    wcp = (targets @ tf.invert(job.tool) @ job.robot.geometry.B6_inv)[:, :3, 3]
    wz = wcp @ job.base2world[2, :3] + job.base2world[2, 3]
    raw = limits.slacks(box2world[None], theta[None], wz[None], job.robot)
    out = {k: (float(v[0]) if k in ("table", "keepout") else np.asarray(v[0])) for k, v in raw.items()}
    ok = np.ones(theta.shape[0], dtype=bool)
    for v in out.values():
        ok &= np.asarray(v) >= -1e-9
    return out, ok


def _tool_angles(job, targets, s):
    """``(N,)`` rad: the angles of an off-axis ``tool_axis`` (the TCP off the flange axis:
    :meth:`cellplace.optimize.toolaxis.ToolAngleFreedom.best_angles`, the largest worst joint
    margin per pose beyond ``optimize.min_margin``, as the optimiser's result; with
    ``optimize.continuity`` angles of one motion where the per-pose ones break it and such are
    found), or None (no key, or the closed form of :func:`_tool_axis`)."""
    if not any(p is not None for p in getattr(job, "op_tool_axis", ())):
        return None
    from .optimize.toolaxis import Motion, ToolAngleFreedom, ToolAxis

    axis = ToolAxis.for_job(job)
    if not isinstance(axis, ToolAngleFreedom):
        return None
    motion = Motion(job.index, job.operation) if getattr(job.optimize, "continuity", True) else None
    return axis.best_angles(job.robot, s, targets, job.tool, job.optimize.min_margin, motion)


def _turned(targets, psi):
    """``targets @ Rz(psi)`` per pose."""
    from .optimize.toolaxis import rz

    return targets @ rz(psi)


def _tool_axis(job, q):
    """The operations' ``tool_axis``: q6 turned per pose by the closed-form rule of
    :mod:`cellplace.optimize.toolaxis` (q6 at the middle of its range, or as near as the
    interval allows), then wrapped into the limits; returns ``(q, psi (N,) rad or None)``."""
    if not any(p is not None for p in getattr(job, "op_tool_axis", ())):
        return q, None  # no key: the optimize package is not even imported
    from .optimize.toolaxis import ToolAxis

    axis = ToolAxis.for_job(job)
    psi, _ = axis.choose(q[:, 5])
    q = q.copy()
    q[:, 5] = q[:, 5] + axis.kappa * psi
    return job.robot.wrap_into_limits(q), psi


def _pose_measures(robot, q, theta, tool):
    """Singularity measures and manipulability, each (N,), in blocks of :data:`kin.CHUNK` poses:
    the (block, 8, 4, 4) link frames and (block, 6, 6) Jacobians stay in cache, so the time per
    pose does not grow with N (whole-batch temporaries of 100,000 poses are ~100 MB each)."""
    n = q.shape[0]
    if n <= kin.CHUNK:
        jac = kin.jacobian(robot, q, tool)
        return (*_singularity_measures(robot, theta), *kin.manipulability(jac, robot.reach))
    out = [np.empty(n) for _ in range(5)]
    for i in range(0, n, kin.CHUNK):
        block = slice(i, i + kin.CHUNK)
        jac = kin.jacobian(robot, q[block], tool)
        for arr, part in zip(out, (*_singularity_measures(robot, theta[block]), *kin.manipulability(jac, robot.reach))):
            arr[block] = part
    return tuple(out)


def _close_travel(res):
    """Joint travel ``(E, 6)`` rad between close pairs: grid neighbours and operations at one position."""
    m = res.motion
    n = res.n
    steps = np.stack([np.arange(n - 1), np.arange(1, n)], -1) if n > 1 else np.zeros((0, 2), int)
    same = np.all(res.index[steps[:, 0]] == res.index[steps[:, 1]], axis=1)
    return np.concatenate([m.pair_travel, m.step_travel[same]])


def _singularity_measures(robot, theta):
    """``|sin theta5|``, shoulder distance (m) and elbow bend (rad), each (N,), from DH angles (N, 6)."""
    frames = link_frames(robot, theta)  # (N, 8, 4, 4)
    wcp = frames[:, 4, :3, 3]
    e = robot.geometry.e
    shoulder = np.sqrt(np.maximum(wcp[:, 0] ** 2 + wcp[:, 1] ** 2 - e * e, 0.0))
    # WCP relative to the origin of DH frame 1 (on axis 2), in frame 1: the arm plane is x1-y1
    f1 = frames[:, 1]
    u = np.einsum("nji,nj->ni", f1[:, :3, :3], wcp - f1[:, :3, 3])
    r2 = u[:, 0] ** 2 + u[:, 1] ** 2
    a2, l3 = abs(robot.geometry.a2), robot.geometry.L3
    c = np.clip((r2 - a2 * a2 - l3 * l3) / (2 * a2 * l3), -1.0, 1.0)
    return np.abs(np.sin(theta[:, 4])), shoulder, np.arccos(c)


def target_shoulder_distance(robot, tcp2base, tool):
    """``sqrt(R^2 - e^2)`` (m, (N,)) of the target's WCP: R its distance to axis 1, e the lateral offset.

    The WCP is the origin of ``tcp2base @ inv(tool) @ inv(B6)`` (the flange moved back
    along the wrist), so the value is the target's, also when the arm cannot reach it.
    """
    wcp = (tcp2base @ tf.invert(tool) @ robot.geometry.B6_inv)[..., :3, 3]
    e = robot.geometry.e
    return np.sqrt(np.maximum(wcp[..., 0] ** 2 + wcp[..., 1] ** 2 - e * e, 0.0))


def _reasons(res):
    n = res.n
    out = [[] for _ in range(n)]
    lower = res.job.robot.lower / DEG
    upper = res.job.robot.upper / DEG
    q5 = res.q[:, 4] / DEG
    for i in np.flatnonzero(~res.reachable):
        v = res.v[i] / MM
        if v > 0:
            out[i].append(f"out of reach by {v:.1f} mm")
        elif v < 0:
            out[i].append(f"too close to the shoulder by {-v:.1f} mm")
        if res.lateral[i] > kin.REACH_TOL:
            out[i].append(
                f"unreachable by {res.lateral[i] / MM:.1f} mm even with the virtual axis (WCP too close to axis 1)"
            )
    for i in np.flatnonzero(res.reachable & ~res.within_limits):
        for j in np.flatnonzero(res.beyond[i]):
            limit = upper[j] if res.q[i, j] > res.job.robot.upper[j] else lower[j]
            out[i].append(f"joint {j + 1} beyond {limit:+g}° by {res.excess[i, j] / DEG:.1f}°")
    _cell_reasons(res, out)
    sing = res.singular
    for i in np.flatnonzero(res.reachable):
        bits = int(sing[i])
        if bits & kin.SING_SHOULDER:
            out[i].append("singular: shoulder (WCP on axis 1)")
        elif res.shoulder[i] < NEAR_SINGULAR_SHOULDER:
            out[i].append(f"near singular: shoulder (WCP {res.shoulder[i] / MM:.1f} mm from axis 1)")
        bend = res.elbow_bend[i]
        if bits & kin.SING_ELBOW:
            out[i].append(f"singular: elbow (arm {'stretched' if bend < np.pi / 2 else 'folded'})")
        elif bend < NEAR_SINGULAR_ANGLE:
            out[i].append(f"near singular: elbow (arm {bend / DEG:.1f}° from stretched)")
        elif np.pi - bend < NEAR_SINGULAR_ANGLE:
            out[i].append(f"near singular: elbow (arm {(np.pi - bend) / DEG:.1f}° from folded)")
        if bits & kin.SING_WRIST:
            out[i].append(f"singular: wrist (q5 = {q5[i]:.1f}°)")
        elif res.wrist[i] < np.sin(NEAR_SINGULAR_ANGLE):
            out[i].append(f"near singular: wrist (q5 = {q5[i]:.1f}°)")
    if res.motion is not None:  # the breaks a pose ends (its later pose in the pair)
        for i, texts in enumerate(res.motion.pose_reasons):
            out[i].extend(texts)
    return out


def _cell_reasons(res, out):
    """Reasons of the cell constraints: the box's (on every pose) and each pose's clearance."""
    cell = res.cell
    if not cell:
        return
    spec = res.job.optimize
    box = []
    if cell.get("table", 0.0) < -1e-9:
        box.append(f"box footprint {-cell['table'] / MM:.1f} mm outside the table")
    if cell.get("keepout", 0.0) < -1e-9:
        box.append(
            f"box footprint {-cell['keepout'] / MM:.1f} mm inside the keep-out around axis 1 (radius {spec.keepout / MM:g} mm)"
        )
    for i in range(res.n):
        out[i].extend(box)
    for key, what in (("elbow", "elbow"), ("wcp", "wrist centre")):
        if key in cell:
            for i in np.flatnonzero(cell[key] < -1e-9):
                out[i].append(f"{what} {-cell[key][i] / MM:.1f} mm below the floor clearance")


# --------------------------------------------------------------------------------------
# records for JSON and CSV (mm, deg)

CSV_COLUMNS = (
    "k",
    "l",
    "operation",
    "feasible",
    "reachable",
    "within_limits",
    "v_mm",
    "lateral_mm",
    "q1_deg",
    "q2_deg",
    "q3_deg",
    "q4_deg",
    "q5_deg",
    "q6_deg",
    "q_virtual_deg",
    "margin_deg",
    "margin_joint",
    "tcp_x_mm",
    "tcp_y_mm",
    "tcp_z_mm",
    "tcp_a_deg",
    "tcp_b_deg",
    "tcp_c_deg",
    "wrist_sin_q5",
    "shoulder_mm",
    "elbow_bend_deg",
    "yoshikawa",
    "inverse_condition",
    "reasons",
    "step_deg",
    "step_joint",
    "motion_breaks",
)


def csv_columns(res):
    """The CSV header of :func:`csv_rows`: :data:`CSV_COLUMNS`, plus ``tool_axis_deg`` when the
    job has a ``tool_axis`` (the rotation about the TCP z chosen per pose)."""
    return CSV_COLUMNS + (("tool_axis_deg",) if res.tool_axis is not None else ())


def csv_rows(res, start=0, stop=None):
    """CSV rows (lists of strings, :data:`CSV_COLUMNS` order), one per pose; mm and deg.

    A pose out of reach has no joint solution: its ``q1_deg`` .. ``q6_deg``,
    ``within_limits``, ``margin_deg`` and ``margin_joint`` are empty, and so are the
    singularity and manipulability values of those joints (``wrist_sin_q5``,
    ``elbow_bend_deg``, ``yoshikawa``, ``inverse_condition``; ``shoulder_mm`` is the
    target's and stays); ``q_virtual_deg`` holds the virtual robot's six joints
    (space-separated; they show how the stretched/folded arm points, they are not a
    solution). ``step_deg`` and ``step_joint`` are empty for the first pose of the
    visiting order (no previous pose) and without a motion record.

    Poses ``start`` to ``stop`` (default: all); :func:`iter_csv_rows` gives them block by block.
    """
    start, stop, _ = slice(start, stop).indices(res.n)
    xyz, abc = tf.xyzabc_from_frame(res.tcp2base[start:stop])
    xyz, abc = xyz / MM, abc / DEG
    q = (res.q[start:stop] / DEG).tolist()
    names = res.job.operation_names
    reasons = res.reasons
    step, step_joint = _step_from_previous(res)
    has_step = res.motion is not None
    breaks = res.motion.pose_reasons if res.motion is not None else [[] for _ in range(res.n)]
    rows = []
    for n, i in enumerate(range(start, stop)):
        reach = bool(res.reachable[i])
        joints = [f"{x:.6f}" for x in q[n]]
        rows.append(
            [
                str(int(res.index[i, 0])),
                str(int(res.index[i, 1])),
                names[res.operation[i]],
                str(bool(res.feasible[i])).lower(),
                str(bool(res.reachable[i])).lower(),
                str(bool(res.within_limits[i])).lower() if reach else "",
                f"{res.v[i] / MM:.6f}",
                f"{res.lateral[i] / MM:.6f}",
                *(joints if reach else [""] * 6),
                "" if reach else " ".join(joints),
                f"{res.margin_min[i] / DEG:.6f}" if reach else "",
                str(int(res.margin_joint[i]) + 1) if reach else "",
                *(f"{x:.6f}" for x in xyz[n]),
                *(f"{x:.6f}" for x in abc[n]),
                f"{res.wrist[i]:.6g}" if reach else "",  # the virtual robot's: no joint solution
                f"{res.shoulder[i] / MM:.6f}",  # the target's WCP: also out of reach
                f"{res.elbow_bend[i] / DEG:.6f}" if reach else "",
                f"{res.yoshikawa[i]:.6g}" if reach else "",
                f"{res.inv_condition[i]:.6g}" if reach else "",
                "; ".join(reasons[i]),
                f"{step[i] / DEG:.6f}" if i and has_step else "",  # the first pose has no previous one
                str(int(step_joint[i]) + 1) if i and has_step else "",
                "; ".join(breaks[i]),
            ]
        )
        if res.tool_axis is not None:
            rows[-1].append(f"{res.tool_axis[i] / DEG:.6f}")
    return rows


def design_reasons(job, checked):
    """Per pose a list of the ``optimize:`` design keys it violates (``reach_margin``,
    ``min_elbow``, ``min_wrist``; empty when none is set), e.g. ``min_wrist: q5 3.2° from
    the straight wrist, below 10°``. Measured as in :func:`check`: the elbow's bend from
    stretched, the WCP's radial distance ``min(r_stretched - r, r - r_folded)`` in the arm
    plane (from the bend), ``asin |sin theta5|``; to 1e-9 (rad, or m)."""
    spec = job.optimize
    out = [[] for _ in range(checked.n)]
    if not (spec.reach_margin > 0 or spec.min_elbow > 0 or spec.min_wrist > 0):
        return out
    g = job.robot.geometry
    a2, l3 = abs(g.a2), g.L3
    bend = checked.elbow_bend
    r = np.sqrt(np.maximum(a2 * a2 + l3 * l3 + 2 * a2 * l3 * np.cos(bend), 0.0))
    radial = np.minimum(a2 + l3 - r, r - abs(a2 - l3))
    wrist = np.arcsin(np.minimum(checked.wrist, 1.0))
    for i in np.flatnonzero(checked.reachable):
        if spec.reach_margin > 0 and radial[i] < spec.reach_margin - 1e-9:
            out[i].append(
                f"reach_margin: WCP {radial[i] / MM:.1f} mm from the workspace boundary, below {spec.reach_margin / MM:g} mm"
            )
        if spec.min_elbow > 0 and bend[i] < spec.min_elbow - 1e-9:
            out[i].append(f"min_elbow: arm {bend[i] / DEG:.1f}° from stretched, below {spec.min_elbow / DEG:g}°")
        if spec.min_wrist > 0 and wrist[i] < spec.min_wrist - 1e-9:
            out[i].append(
                f"min_wrist: q5 {wrist[i] / DEG:.1f}° from the straight wrist, below {spec.min_wrist / DEG:g}°"
            )
    return out


#: poses per block of :func:`iter_csv_rows`
CSV_BLOCK = 2000


def iter_csv_rows(res, block=None):
    """The rows of :func:`csv_rows`, built ``block`` (default :data:`CSV_BLOCK`) poses at a time
    (bounded memory for big jobs)."""
    block = int(block or CSV_BLOCK)
    for start in range(0, res.n, block):
        yield from csv_rows(res, start, start + block)


def _step_from_previous(res):
    """Largest joint travel (rad) from the previous pose of the visiting order ``(N,)`` and
    its joint ``(N,)`` 0-based (0 and joint 0 for the first pose); charted, no wrap."""
    n = res.n
    if res.motion is None or n < 2:
        return np.zeros(n), np.zeros(n, dtype=int)
    st = res.motion.step_travel
    return np.concatenate([[0.0], st.max(axis=1)]), np.concatenate([[0], st.argmax(axis=1)])


def verify(job, checked):
    """Whether ``checked`` (a :class:`CheckResult` of ``job``) is feasible by the exact check,
    keeps the job's ``optimize.min_margin`` (to 1e-9 rad) at every pose and the design keys
    ``reach_margin``, ``min_elbow``, ``min_wrist`` (:func:`design_reasons`), and is one
    motion when the job requires it (``optimize.continuity``: :attr:`CheckResult.ok`).

    The verdict of ``cellplace optimize``: the optimiser's own ``feasible`` flag is not trusted.
    """
    ok = bool(checked.ok and checked.margin_min.min() >= job.optimize.min_margin - 1e-9)
    return ok and not any(design_reasons(job, checked))
