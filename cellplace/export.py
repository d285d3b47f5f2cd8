"""Controller files for a box frame: KUKA KRL, ABB RAPID, FANUC LS, Stäubli VAL3, RoboDK CSV, JSON.

Pure library (no click). :func:`prepare` checks every pose of a job with the box at
``box2world`` in one configuration (:func:`cellplace.check.check`) and **refuses**
(:class:`~cellplace.errors.InputError`, naming the job file and ``frame``) when any pose
is infeasible: a controller file never carries a pose that cellplace knows to be out of
reach or beyond a limit. :func:`render` turns the result into files (name -> text),
:func:`write` writes them whole or not at all.

Frames. The box frame is given relative to the cell's world (``box2world``) and to the
robot base (``box2base = inv(base2world) @ box2world``; ``job.base2world`` honoured).
Every Cartesian target is the TCP relative to the **box frame** (``job.slot2box``), i.e.
the target is taught in the user frame / work object / base that holds the box, and the
controller file stays valid when only the box frame is corrected on the pendant.

Vendor conventions (geometric configuration ``s = shoulder + 2*elbow + 4*wrist``, bits
1 = back / down / flip; see docs/conventions.md "Vendors' configuration data", which
gives every fact with its public source):

* **KUKA** Status ``S`` (KSS expert / system integrator manual, bit table as quoted in
  robot-forum.com thread 7173 "x_value of wrist root point": bit 0 = 1 in the *overhead*
  area, WCP at negative x of the A1 frame; bit 1 = 1 for A3 >= phi, the stretched-arm
  angle; bit 2 = 1 for A5 < 0. RoboDK's KUKA post processor (ros-industrial-attic/
  robodk_postprocessors KUKA_KRC2.py ``conf_2_str``) writes bit 0 for *rear*, bit 1 for
  elbow *up*, bit 2 for *flip*, default ``'B010'``; visose/Robots
  src/Robots/Manufacturers/KUKA/Krl.cs sets bit 0 for its *Shoulder* (back) solution)::

      S = shoulder + 2 * (1 - (shoulder XOR elbow)) + 4 * wrist

  so ``front-up-noflip`` is S = 2 ('B010') and ``front-up-flip`` S = 6. Turn ``T``: bit
  n = 1 when axis n+1 < 0 (same sources: ``joints_2_turn_str``, Krl.cs ``turnNum``).
* **ABB** confdata ``[cf1, cf4, cf6, cfx]``: cfN = floor(axis N / 90 deg), the quadrant,
  negative below 0 (CEAD-group/py-opw-kinematics src/axis_configuration.rs
  ``quadrant``); ``cfx = 4 * (WCP behind axis 1) + 2 * (WCP behind the lower arm) +
  (axis 5 negative)`` (RAPID reference manual table as quoted in CEAD-group/
  py-opw-kinematics, file AXIS_CONFIGURATION at the repository root), i.e.
  ``4 * shoulder + 2 * (shoulder XOR elbow) + wrist``.
* **FANUC** ``CONFIG : 'F|N U|D T|B, t1, t4, t6'``: F = J5 >= 0, N = J5 < 0 (RoboDK
  Fanuc_R30iA.py comment "F means axis 5 >= 0, N means axis 5 < 0";
  tesseract_planning robot_config.h ``getRobotConfig``), so N is our ``flip``; T = WCP
  in front (both sources, and visose/Robots FanucPostProcessor.cs); U = elbow up
  relative to the robot's facing direction (shoulder XOR elbow = 0, unverified for back
  poses); turn number of J1, J4, J6 ``sign(q) * floor((|q| + 180) / 360)``
  (Fanuc_R30iA.py ``angle_2_turn``). W, P, R: ``Rz(R) Ry(P) Rx(W)`` (RoboDK robomath
  ``Fanuc_2_Pose = xyzrpw_2_pose``: transl * rotz(R) * roty(P) * rotx(W)), so
  (W, P, R) = (C, B, A) of our ABC.
* **Stäubli** VAL3 ``config``: shoulder ``lefty`` = front, ``righty`` = back; elbow
  ``epositive`` = elbow up relative to the facing direction; wrist ``wpositive`` =
  J5 > 0 (visose/Robots src/Robots/Manufacturers/Staubli/Val3.cs; the shoulder also by the
  SoftMC-Wiki "PUMA robot" page for the Stäubli RX family: righty when +J2 lifts the wrist,
  which differs from ours only for a WCP between axis 1 and axis 2; otherwise unverified).
  trsf ``x, y, z, rx, ry, rz`` = ``Trans Rx(rx) Ry(ry) Rz(rz)`` (RoboDK robomath
  ``TxyzRxyz_2_Pose``, visose GeometryUtil ``ToEulerXYZ``).
* **ABB** quaternions ``[q1, q2, q3, q4]`` with q1 = w (:func:`cellplace.transforms.quat_from_matrix`).

Printed precision: lengths 4 decimals (mm), angles 6 decimals (deg), quaternions 9
decimals; enough that a target read back lands within 1e-3 mm of the exact TCP frame.
"""

from __future__ import annotations

import datetime as _dt
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__
from . import kinematics as kin
from . import transforms as tf
from .errors import InputError
from .units import DEG, MM

__all__ = [
    "FORMATS",
    "RENDERERS",
    "UNVERIFIED",
    "ExportData",
    "abb_confdata",
    "abb_pose",
    "abb_quadrant",
    "export",
    "fanuc_config",
    "fanuc_turn",
    "fanuc_xyzwpr",
    "kuka_status",
    "kuka_turn",
    "kuka_xyzabc",
    "load_source",
    "prepare",
    "render",
    "staubli_config",
    "staubli_xyzrxryrz",
    "write",
]

FORMATS = ("krl", "rapid", "fanuc", "staubli", "robodk", "json")

#: what no public source settled; printed in every file's header
UNVERIFIED = {
    "all": [
        "nothing here was run on a real controller; check one pose on the pendant before running the program",
        "robot geometry and joint conventions come from the robot file (see its source/checked keys)",
    ],
    "krl": [
        "S bit 2 at A5 = 0 exactly (singular wrist): manuals are quoted both as 'A5 < 0' and 'A5 <= 0'",
        "the stretched-arm angle phi of S bit 1 is per robot type; forum reports note manual errors",
        "BASE_DATA/TOOL_DATA numbers 1 and the $ROBROOT setting are assumptions about the cell",
        "a PUBLIC data list without a .src module, loaded as is (KSS 8 assumed)",
    ],
    "rapid": [
        "cfx for parallel-arm robots (e.g. IRB 2400): the quoted table is for serial-link robots",
        "tooldata load (mass 1 kg, centre of gravity on the flange axis) is a placeholder: set the real load",
    ],
    "fanuc": [
        "U/D for poses behind axis 1 (taken relative to the robot's facing direction)",
        "F/N from J5 in the robot file's joint convention (FANUC's own J5 assumed)",
        "UF 1 / UT 1 numbers and the LS header attributes are assumptions; comment lines may be truncated",
    ],
    "staubli": [
        "elbow and wrist names follow one open-source post processor; lefty/righty for a WCP between axis 1 and axis 2",
        "frame relative to world[0]; VAL3's world is assumed to be the robot base",
    ],
    "robodk": [
        "_robodk_xyzwpr.csv follows the example importer script of RoboDK's API repository;"
        " RoboDK's built-in CSV import was not checked",
    ],
    "json": [],
}


# --------------------------------------------------------------------------------------
# configuration data (pure functions; s = configuration index, q controller joints in rad)


def _bits(s):
    s = int(kin.parse_config(s))
    return s & 1, (s >> 1) & 1, (s >> 2) & 1


def kuka_status(s):
    """KUKA Status S (int 0..7) of configuration ``s`` (see the module docstring for sources)."""
    shoulder, elbow, wrist = _bits(s)
    return shoulder + 2 * (1 - (shoulder ^ elbow)) + 4 * wrist


def kuka_turn(q):
    """KUKA Turn T (int ``(...)``) of joints ``(..., 6)`` (rad): bit n set when axis n+1 < 0."""
    q = np.asarray(q, dtype=float)
    return ((q < 0) * (1 << np.arange(6))).sum(axis=-1)


def abb_quadrant(angle):
    """ABB quadrant number floor(angle / 90 deg) (int ``(...)``), angle in rad."""
    return np.floor(np.asarray(angle, dtype=float) / (np.pi / 2) + 1e-12).astype(int)


def abb_confdata(s, q):
    """ABB confdata ``[cf1, cf4, cf6, cfx]`` (ints) of configuration ``s`` and joints ``q`` (6,) rad."""
    shoulder, elbow, wrist = _bits(s)
    q = np.asarray(q, dtype=float)
    cf = abb_quadrant(q[[0, 3, 5]])
    return [int(cf[0]), int(cf[1]), int(cf[2]), 4 * shoulder + 2 * (shoulder ^ elbow) + wrist]


def fanuc_turn(angle):
    """FANUC turn number (int ``(...)``) of a joint angle (rad): 0 on (-180, 180) deg."""
    a = np.asarray(angle, dtype=float) / DEG
    return (np.sign(a) * np.floor((np.abs(a) + 180.0) / 360.0 + 1e-12)).astype(int)


def fanuc_config(s, q):
    """FANUC configuration string, e.g. ``'N U T, 0, 0, 0'``, of configuration ``s`` and joints ``q`` (rad)."""
    shoulder, elbow, wrist = _bits(s)
    q = np.asarray(q, dtype=float)
    flip = "N" if wrist else "F"
    up = "D" if shoulder ^ elbow else "U"
    top = "B" if shoulder else "T"
    t1, t4, t6 = (int(fanuc_turn(q[i])) for i in (0, 3, 5))
    return f"{flip} {up} {top}, {t1}, {t4}, {t6}"


def staubli_config(s):
    """Stäubli VAL3 config ``(shoulder, elbow, wrist)`` names of configuration ``s``."""
    shoulder, elbow, wrist = _bits(s)
    return (
        "righty" if shoulder else "lefty",
        "enegative" if shoulder ^ elbow else "epositive",
        "wnegative" if wrist else "wpositive",
    )


# --------------------------------------------------------------------------------------
# orientation forms


def kuka_xyzabc(frame):
    """(X, Y, Z) mm and (A, B, C) deg of a frame (4, 4): ``Trans Rz(A) Ry(B) Rx(C)``."""
    xyz, abc = tf.xyzabc_from_frame(frame)
    return xyz / MM, abc / DEG


def fanuc_xyzwpr(frame):
    """(X, Y, Z) mm and (W, P, R) deg: ``Trans Rz(R) Ry(P) Rx(W)``, i.e. (W, P, R) = (C, B, A)."""
    xyz, abc = kuka_xyzabc(frame)
    return xyz, abc[..., ::-1]


def staubli_xyzrxryrz(frame):
    """(x, y, z) mm and (rx, ry, rz) deg: ``Trans Rx(rx) Ry(ry) Rz(rz)``; ry in [-90, 90]."""
    frame = np.asarray(frame, dtype=float)
    r = frame[..., :3, :3]
    cb = np.hypot(r[..., 0, 0], r[..., 0, 1])
    ry = np.arctan2(r[..., 0, 2], cb)
    lock = cb < 1e-12
    rx = np.where(lock, np.arctan2(r[..., 2, 1], r[..., 1, 1]), np.arctan2(-r[..., 1, 2], r[..., 2, 2]))
    rz = np.where(lock, 0.0, np.arctan2(-r[..., 0, 1], r[..., 0, 0]))
    return frame[..., :3, 3] / MM, np.stack([rx, ry, rz], axis=-1) / DEG


def abb_pose(frame):
    """ABB pose ``[[x, y, z], [q1, q2, q3, q4]]`` (mm; quaternion w first) of a frame (4, 4)."""
    frame = np.asarray(frame, dtype=float)
    return frame[:3, 3] / MM, tf.quat_from_matrix(frame[:3, :3])


# --------------------------------------------------------------------------------------
# the data every format is written from


@dataclass(eq=False)
class ExportData:
    """Everything :func:`render` writes, SI inside. N poses in visiting order (job order:
    positions, and the operations inside a position).

    ``box2world``, ``box2base``, ``base2world``, ``tool`` (4, 4); ``tcp2box`` and
    ``tcp2base`` (N, 4, 4); ``q`` (N, 6) controller joints (rad); ``labels`` N strings
    ``(k,l) operation``; ``configuration`` 0..7; ``generated`` ISO date (UTC).
    """

    job: object
    configuration: int
    box2world: np.ndarray
    box2base: np.ndarray
    base2world: np.ndarray
    tool: np.ndarray
    tcp2box: np.ndarray
    tcp2base: np.ndarray
    q: np.ndarray
    labels: list
    generated: str

    @property
    def n(self):
        return int(self.q.shape[0])

    @property
    def name(self):
        return kin.CONFIG_NAMES[self.configuration]


def prepare(job, box2world=None, configuration=None, generated=None):
    """Check the job with the box at ``box2world`` (default the job's frame) -> :class:`ExportData`.

    Raises :class:`InputError` (``<job file>: frame: ...``) when any pose is infeasible:
    export refuses to write such poses. ``generated`` (str) fixes the date in the headers.
    """
    from .check import check

    res = check(job, box2world=box2world, configuration=configuration)
    if not res.all_feasible:
        raise InputError(
            job.file,
            "frame",
            f"{res.summary(max_items=3)}; export writes only frames at which every pose is feasible",
        )
    box2world = res.box2world
    box2base = tf.invert(job.base2world) @ box2world
    tcp2box, tcp2base = np.asarray(job.slot2box, dtype=float), res.tcp2base
    if res.tool_axis is not None:  # tool_axis: the targets turned by the chosen angle, as the joints reach them
        from .optimize.toolaxis import rz

        tcp2box, tcp2base = tcp2box @ rz(res.tool_axis), tcp2base @ rz(res.tool_axis)
    if generated is None:
        generated = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    return ExportData(
        job=job,
        configuration=res.configuration,
        box2world=box2world,
        box2base=box2base,
        base2world=np.asarray(job.base2world, dtype=float),
        tool=np.asarray(job.tool, dtype=float),
        tcp2box=tcp2box,
        tcp2base=tcp2base,
        # joints as printed (6 decimals in deg): S/T, quadrants and turn numbers derive from
        # the values in the file, so a joint printed as 0.000000 never sets a 'negative' bit
        q=np.round(res.q / DEG, 6) * DEG + 0.0,
        labels=[res.label(i) for i in range(res.n)],
        generated=generated,
    )


# --------------------------------------------------------------------------------------
# text helpers


def _f(x, digits):
    v = round(float(x), digits) + 0.0  # no -0.0
    return f"{v:.{digits}f}"


def _mm(x):
    return _f(x, 4)


def _deg(x):
    return _f(x, 6)


def _quat(x):
    return _f(x, 9)


def _stem(data):
    text = re.sub(r"[^A-Za-z0-9_]", "_", str(data.job.name)).strip("_") or "cellplace"
    return text


def _header_lines(data, fmt):
    job = data.job
    lines = [
        f"cellplace {__version__} export, format {fmt}",
        f"job: {job.name} ({Path(job.file).as_posix()}), robot: {job.robot.name}",
        f"generated: {data.generated}",
        f"configuration: {data.configuration} {data.name}; {data.n} poses, all feasible (cellplace check)",
        "targets: TCP relative to the box frame (the base / work object / user frame below), mm and deg",
        "NOT VERIFIED:",
    ]
    lines += [f"  - {item}" for item in UNVERIFIED["all"] + UNVERIFIED[fmt]]
    return lines


def _kuka_frame(frame):
    xyz, abc = kuka_xyzabc(frame)
    return (
        ",".join(f"{k} {_mm(v)}" for k, v in zip("XYZ", xyz))
        + ","
        + ",".join(f"{k} {_deg(v)}" for k, v in zip("ABC", abc))
    )


def _kuka_name(prefix, i):
    return f"{prefix}{i + 1}"


def render_krl(data):
    """KUKA: one .dat data list with FRAME, E6POS and E6AXIS declarations."""
    stem = _stem(data)
    module = f"CP_{stem}"[:24].upper()
    out = ["&ACCESS RVP", "&REL 1", f"DEFDAT {module} PUBLIC"]
    out += [f"; {line}" for line in _header_lines(data, "krl")]
    out += [
        "; Frames to type in (BASE_DATA[1] holds the box, TOOL_DATA[1] the tool):",
        f"; $ROBROOT (robot base in $WORLD, the job's base2world) = {{{_kuka_frame(data.base2world)}}}",
        "; BASE_DATA[1] is relative to $WORLD: use CP_BOX_WORLD with that $ROBROOT,",
        "; or CP_BOX_ROBOT when $ROBROOT = $NULLFRAME (world = robot base). As $config.dat lines:",
        f";   BASE_DATA[1]={{{_kuka_frame(data.box2world)}}}",
        f";   BASE_DATA[1]={{{_kuka_frame(data.box2base)}}}   ($ROBROOT = $NULLFRAME)",
        f";   TOOL_DATA[1]={{{_kuka_frame(data.tool)}}}",
        f"DECL GLOBAL FRAME CP_BOX_WORLD={{{_kuka_frame(data.box2world)}}}",
        f"DECL GLOBAL FRAME CP_BOX_ROBOT={{{_kuka_frame(data.box2base)}}}",
        f"DECL GLOBAL FRAME CP_TOOL={{{_kuka_frame(data.tool)}}}",
        f"; E6POS relative to BASE_DATA[1] with TOOL_DATA[1]; S/T from configuration {data.name}",
    ]
    status = kuka_status(data.configuration)
    ext = ",".join(f"E{i} 0.0" for i in range(1, 7))
    for i in range(data.n):
        t = int(kuka_turn(data.q[i]))
        out.append(f"; pose {i + 1}: {data.labels[i]}, S 'B{status:03b}', T 'B{t:06b}'")
        out.append(
            f"DECL GLOBAL E6POS {_kuka_name('XCP', i)}={{{_kuka_frame(data.tcp2box[i])},S {status},T {t},{ext}}}"
        )
        joints = ",".join(f"A{j + 1} {_deg(v)}" for j, v in enumerate(data.q[i] / DEG))
        out.append(f"DECL GLOBAL E6AXIS {_kuka_name('XCPJ', i)}={{{joints},{ext}}}")
    out.append("ENDDAT")
    # KRL wants the DEFDAT name to be the file's name
    return {f"{module.lower()}.dat": "\n".join(out) + "\n"}


def _rapid_pose(frame):
    xyz, quat = abb_pose(frame)
    return "[[" + ",".join(_mm(v) for v in xyz) + "],[" + ",".join(_quat(v) for v in quat) + "]]"


def render_rapid(data):
    """ABB: one RAPID module with tooldata, wobjdata, robtarget and jointtarget declarations."""
    stem = _stem(data)
    out = [f"MODULE CP_{stem}"[:39]]
    out += [f"  ! {line}" for line in _header_lines(data, "rapid")]
    nine = ",".join(["9E+09"] * 6)
    out += [
        "  ! tool: tframe relative to tool0; load data are placeholders (see NOT VERIFIED)",
        f"  PERS tooldata tCellplace:=[TRUE,{_rapid_pose(data.tool)},[1,[0,0,1],[1,0,0,0],0,0,0]];",
        "  ! box: uframe relative to the world frame (the robot base sits at the job's base2world)",
        f'  PERS wobjdata wobjBox:=[FALSE,TRUE,"",{_rapid_pose(data.box2world)},[[0,0,0],[1,0,0,0]]];',
        "  ! the same box with uframe relative to the robot base (use when world = robot base)",
        f'  PERS wobjdata wobjBoxBase:=[FALSE,TRUE,"",{_rapid_pose(data.box2base)},[[0,0,0],[1,0,0,0]]];',
        f"  ! robtargets relative to wobjBox; confdata [cf1,cf4,cf6,cfx] of configuration {data.name}",
    ]
    for i in range(data.n):
        cf = abb_confdata(data.configuration, data.q[i])
        out.append(f"  ! pose {i + 1}: {data.labels[i]}")
        out.append(
            f"  CONST robtarget pCp{i + 1}:={_rapid_pose(data.tcp2box[i])[:-1]},"
            f"[{','.join(str(c) for c in cf)}],[{nine}]];"
        )
        joints = ",".join(_deg(v) for v in data.q[i] / DEG)
        out.append(f"  CONST jointtarget jCp{i + 1}:=[[{joints}],[{nine}]];")
    out.append("ENDMODULE")
    return {f"{stem}.mod": "\n".join(out) + "\n"}


def _fanuc_ls(name, comments, motion, positions):
    out = [f"/PROG  {name}", "/ATTR", 'COMMENT\t\t= "cellplace";', "DEFAULT_GROUP\t= 1,*,*,*,*;", "/MN"]
    lines = [f"! {c} ;" for c in comments] + motion
    out += [f"{k + 1:4d}:  {line}" for k, line in enumerate(lines)]
    out += ["/POS"] + positions + ["/END"]
    return "\n".join(out) + "\n"


def _fanuc_frame(frame):
    xyz, wpr = fanuc_xyzwpr(frame)
    return (
        f"X = {_mm(xyz[0])} mm, Y = {_mm(xyz[1])} mm, Z = {_mm(xyz[2])} mm, "
        f"W = {_deg(wpr[0])} deg, P = {_deg(wpr[1])} deg, R = {_deg(wpr[2])} deg"
    )


def render_fanuc(data):
    """FANUC: two LS programs, Cartesian P[] with CONFIG (in UF 1) and joint P[]."""
    stem = _stem(data)
    name = re.sub(r"[^A-Z0-9_]", "_", f"CP_{stem}".upper())[:30]
    jname = name[:28] + "_J"
    comments = _header_lines(data, "fanuc") + [
        f"UFRAME[1] (box, rel. to robot world = base): {_fanuc_frame(data.box2base)}",
        f"UFRAME[1] if the cell world is FANUC's world: {_fanuc_frame(data.box2world)}",
        f"UTOOL[1]: {_fanuc_frame(data.tool)}",
    ]
    comments = [c.replace(";", ",") for c in comments]
    motion = [f"J P[{i + 1}] 10% FINE ;" for i in range(data.n)]
    cart, joint = [], []
    for i in range(data.n):
        xyz, wpr = fanuc_xyzwpr(data.tcp2box[i])
        cart += [
            f"P[{i + 1}]{{",
            "   GP1:",
            f"\tUF : 1, UT : 1,\t\tCONFIG : '{fanuc_config(data.configuration, data.q[i])}',",
            f"\tX = {_mm(xyz[0])}  mm,\tY = {_mm(xyz[1])}  mm,\tZ = {_mm(xyz[2])}  mm,",
            f"\tW = {_deg(wpr[0])} deg,\tP = {_deg(wpr[1])} deg,\tR = {_deg(wpr[2])} deg",
            "};",
        ]
        qd = data.q[i] / DEG
        joint += [
            f"P[{i + 1}]{{",
            "   GP1:",
            "\tUF : 1, UT : 1,",
            f"\tJ1 = {_deg(qd[0])} deg,\tJ2 = {_deg(qd[1])} deg,\tJ3 = {_deg(qd[2])} deg,",
            f"\tJ4 = {_deg(qd[3])} deg,\tJ5 = {_deg(qd[4])} deg,\tJ6 = {_deg(qd[5])} deg",
            "};",
        ]
    labels = [f"P[{i + 1}]: {data.labels[i]}" for i in range(data.n)]
    return {
        # the /PROG name is the file's name (what the controller lists)
        f"{name.lower()}.ls": _fanuc_ls(name, comments + labels, motion, cart),
        f"{jname.lower()}.ls": _fanuc_ls(jname, comments + labels, motion, joint),
    }


def _val3_trsf(frame):
    xyz, r = staubli_xyzrxryrz(frame)
    return (
        f'x="{_mm(xyz[0])}" y="{_mm(xyz[1])}" z="{_mm(xyz[2])}" rx="{_deg(r[0])}" ry="{_deg(r[1])}" rz="{_deg(r[2])}"'
    )


def _xml_comment(text):
    return text.replace("--", "- -")


def render_staubli(data):
    """Stäubli: one VAL3 data file (.dtx) with frame, tool, pointRx and jointRx arrays."""
    stem = _stem(data)
    shoulder, elbow, wrist = staubli_config(data.configuration)
    head = "\n".join(f"  {_xml_comment(line)}" for line in _header_lines(data, "staubli"))
    cell = _xml_comment(f"the box relative to the cell world instead: {_val3_trsf(data.box2world)}")
    points = "\n".join(
        f'        <Value key="{i}" {_val3_trsf(data.tcp2box[i])} shoulder="{shoulder}" elbow="{elbow}" '
        f'wrist="{wrist}" fatherId="fBox[0]" />'
        for i in range(data.n)
    )
    joints = "\n".join(
        f'        <Value key="{i}" ' + " ".join(f'j{j + 1}="{_deg(v)}"' for j, v in enumerate(data.q[i] / DEG)) + " />"
        for i in range(data.n)
    )
    keys = "\n".join(f"  key {i}: {data.labels[i]}" for i in range(data.n))
    text = f"""<?xml version="1.0" encoding="utf-8"?>
<!--
{head}
  fBox: the box relative to world[0] (the robot base); {cell}
{keys}
-->
<Database xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xmlns="http://www.staubli.com/robotics/VAL3/Data/2">
  <Datas>
    <Data name="fBox" access="public" xsi:type="array" type="frame" size="1">
        <Value key="0" {_val3_trsf(data.box2base)} fatherId="world[0]" />
    </Data>
    <Data name="tCellplace" access="public" xsi:type="array" type="tool" size="1">
        <Value key="0" {_val3_trsf(data.tool)} fatherId="flange[0]" />
    </Data>
    <Data name="pCp" access="public" xsi:type="array" type="pointRx" size="{data.n}">
{points}
    </Data>
    <Data name="jCp" access="public" xsi:type="array" type="jointRx" size="{data.n}">
{joints}
    </Data>
  </Datas>
</Database>
"""
    return {f"{stem}.dtx": text}


ROBODK_COLUMNS = (
    "name",
    "k",
    "l",
    "operation",
    "x_mm",
    "y_mm",
    "z_mm",
    "a_deg",
    "b_deg",
    "c_deg",
    "j1_deg",
    "j2_deg",
    "j3_deg",
    "j4_deg",
    "j5_deg",
    "j6_deg",
    "configuration",
)


def render_robodk(data):
    """RoboDK: a CSV of targets relative to the box frame (frame and tool in comment lines)."""
    import csv
    import io

    stem = _stem(data)
    buf = io.StringIO()
    for line in _header_lines(data, "robodk"):
        buf.write(f"# {line}\n")
    buf.write(f"# box frame in the robot base, x y z a b c (Rz Ry Rx): {_plain_frame(data.box2base)}\n")
    buf.write(f"# box frame in the cell world: {_plain_frame(data.box2world)}\n")
    buf.write(f"# tool (TCP in the flange): {_plain_frame(data.tool)}\n")
    buf.write(
        f"# {stem}_robodk_xyzwpr.csv: the same targets, numbers only, for RoboDK's ImportCSV_XYZWPR.py"
        " (x, y, z, rx, ry, rz, index; reference frame = the box, tool as above)\n"
    )
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(ROBODK_COLUMNS)
    names = data.job.operation_names
    for i in range(data.n):
        xyz, abc = kuka_xyzabc(data.tcp2box[i])
        k, m = data.job.index[i]
        writer.writerow(
            [
                f"T{i + 1}",
                int(k),
                int(m),
                names[data.job.operation[i]],
                *(_mm(v) for v in xyz),
                *(_deg(v) for v in abc),
                *(_deg(v) for v in data.q[i] / DEG),
                data.name,
            ]
        )
    # the layout of RoboDK's own importer (RoboDK/RoboDK-API Python/Examples/Scripts/ImportCSV_XYZWPR.py):
    # numbers only, x, y, z, rx, ry, rz (pose = transl * rotz(rz) * roty(ry) * rotx(rx), so
    # rx, ry, rz = c, b, a) and an index; a header line would not load, so it lives in _targets.csv
    plain = io.StringIO()
    for i in range(data.n):
        xyz, abc = kuka_xyzabc(data.tcp2box[i])
        plain.write(",".join([*(_mm(v) for v in xyz), *(_deg(v) for v in abc[::-1]), str(i + 1)]) + "\n")
    return {f"{stem}_targets.csv": buf.getvalue(), f"{stem}_robodk_xyzwpr.csv": plain.getvalue()}


def _plain_frame(frame):
    xyz, abc = kuka_xyzabc(frame)
    return " ".join(_mm(v) for v in xyz) + " " + " ".join(_deg(v) for v in abc)


def _frame_doc(frame):
    xyz, abc = kuka_xyzabc(frame)
    axyz, quat = abb_pose(frame)
    fxyz, wpr = fanuc_xyzwpr(frame)
    sxyz, rxyz = staubli_xyzrxryrz(frame)
    m = np.asarray(frame, dtype=float).copy()
    m[:3, 3] /= MM
    return {
        "xyz": [float(_mm(v)) for v in xyz],
        "abc": [float(_deg(v)) for v in abc],
        "quaternion": [float(_quat(v)) for v in quat],
        "wpr": [float(_deg(v)) for v in wpr],
        "rxryrz": [float(_deg(v)) for v in rxyz],
        "matrix": [[round(float(v), 9) + 0.0 for v in row] for row in m],
    }


def render_json(data):
    """JSON: frames in every vendor's form and per pose the joints and all configuration data."""
    stem = _stem(data)
    names = data.job.operation_names
    poses = []
    for i in range(data.n):
        k, m = data.job.index[i]
        poses.append(
            {
                "name": f"T{i + 1}",
                "index": [int(k), int(m)],
                "operation": names[data.job.operation[i]],
                "tcp_in_box": _frame_doc(data.tcp2box[i]),
                "tcp_in_base": _frame_doc(data.tcp2base[i]),
                "q": [float(_deg(v)) for v in data.q[i] / DEG],
                "kuka": {"S": kuka_status(data.configuration), "T": int(kuka_turn(data.q[i]))},
                "abb": {"confdata": abb_confdata(data.configuration, data.q[i])},
                "fanuc": {"config": fanuc_config(data.configuration, data.q[i])},
                "staubli": dict(zip(("shoulder", "elbow", "wrist"), staubli_config(data.configuration))),
            }
        )
    doc = {
        "cellplace_version": __version__,
        "format": "json",
        "job": str(Path(data.job.file).as_posix()),
        "job_name": data.job.name,
        "robot": data.job.robot.name,
        "generated": data.generated,
        "configuration": data.configuration,
        "configuration_name": data.name,
        "not_verified": UNVERIFIED["all"] + [f"{fmt}: {item}" for fmt in FORMATS for item in UNVERIFIED[fmt]],
        "targets_relative_to": "box",
        "box_in_world": _frame_doc(data.box2world),
        "box_in_base": _frame_doc(data.box2base),
        "base_in_world": _frame_doc(data.base2world),
        "tool": _frame_doc(data.tool),
        "poses": poses,
    }
    return {f"{stem}_export.json": json.dumps(doc, indent=2) + "\n"}


RENDERERS = {
    "krl": render_krl,
    "rapid": render_rapid,
    "fanuc": render_fanuc,
    "staubli": render_staubli,
    "robodk": render_robodk,
    "json": render_json,
}


def render(data, fmt):
    """The files (dict name -> text) of format ``fmt`` (one of :data:`FORMATS`) for :class:`ExportData`."""
    if fmt not in RENDERERS:
        raise ValueError(f"unknown export format '{fmt}'; expected one of {', '.join(FORMATS)}")
    return RENDERERS[fmt](data)


def write(files, out_dir):
    """Write ``files`` (name -> text) into ``out_dir`` whole or not at all; returns the paths written."""
    from .fileio import staged_directory

    with staged_directory(out_dir, owned=frozenset()) as stage:  # other files in out_dir stay
        for name, text in files.items():
            with open(stage.path(name), "w", encoding="utf-8", newline="") as fh:
                fh.write(text)
    return stage.written


def load_source(spec):
    """The job of ``RESULT|JOB``: an ``optimize --out`` folder (its ``result.yaml``, a complete job
    whose frame is the optimum) or a job YAML file."""
    from .job import load_job

    path = Path(spec)
    if path.is_dir():
        result = path / "result.yaml"
        if not result.is_file():
            raise InputError(path, "(folder)", "expected an 'optimize --out' folder holding result.yaml, or a job YAML")
        path = result
    return load_job(path)


def export(job, fmt, box2world=None, configuration=None, generated=None):
    """:func:`prepare` then :func:`render`: the files (name -> text) of one format."""
    return render(prepare(job, box2world=box2world, configuration=configuration, generated=generated), fmt)
