"""Cells: one robot, a movable base and several stations (the ``stations:`` job format).

A cell job (docs/job-files.md, "Cells") has ``stations:``, a list; each station is what a
classic job is without the robot (``box``, ``tcp2slot``, ``operations``, ``configuration``,
``frame``, its own ``optimize: {variables, bounds}``) plus a ``name`` and, optionally,
``relative_to: <station>`` (then ``frame`` is a fixed offset in that station's frame and the
station moves with it). ``base: {frame, variables, bounds}`` places the robot base in the
world and frees x, y, z, a, b, c of it; the cell-level ``optimize:`` holds what is shared
(objective, solver, smoothing, angle_scale, min_margin, max_iterations). ``order:`` lists
the station names in visiting order (station by station); tables, JSON and files follow it.

A file without ``stations:`` is a classic job (:func:`cellplace.job.load_job`), unchanged.
Each station is also a :class:`~cellplace.job.Job` (``Station.job``, its base the cell's
start base), so :func:`cellplace.check.check` checks it as it checks a job.

Lengths in m and angles in rad inside, mm and deg (or the file's ``units:``) in files.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import check as chk
from . import transforms as tf
from .errors import InputError
from .job import (
    REQUIRED_HINTS,
    VARIABLES,
    Job,
    OptimizeSpec,
    _plain,
    _read_box,
    _read_configuration,
    _read_operations,
    _read_robot,
    frame_dict,
    frame_yaml,
    read_frame,
    read_optimize,
)
from .kinematics import CONFIG_NAMES
from .plausible import MAX_POSES_ENV, Units, check_job_numbers, max_poses
from .robot import is_path_spec
from .schema import Field, load_yaml, parse_yaml
from .units import MM2, m_to_mm, rad_to_deg, read_units

__all__ = [
    "CELL_KEYS",
    "STATION_KEYS",
    "BASE_KEYS",
    "Station",
    "Cell",
    "is_cell_data",
    "load_cell",
    "maybe_load_cell",
    "parse_cell",
    "cell_problem",
    "optimize_cell_job",
    "check_cell",
    "CellCheck",
    "cell_check_document",
    "cell_optimize_document",
    "cell_yaml",
    "cell_csv_rows",
    "write_cell_outputs",
]

CELL_KEYS = {"name", "description", "robot", "tool", "units", "base", "base2world", "optimize", "order", "stations"}
STATION_KEYS = {
    "name",
    "description",
    "box",
    "tcp2slot",
    "operations",
    "configuration",
    "frame",
    "optimize",
    "relative_to",
}
BASE_KEYS = {"frame", "variables", "bounds"}
#: the cell-level optimize keys (the variables and bounds belong to the base and the stations)
CELL_OPTIMIZE_KEYS = {"objective", "solver", "smoothing", "angle_scale", "min_margin", "max_iterations"}
CELL_OBJECTIVES = ("nearest", "margin", "manipulability", "feasibility")


@dataclass(frozen=True, eq=False)
class Station:
    """One station: ``name``; ``job`` the station as a :class:`Job` (``box2world`` its start
    frame in the world, ``base2world`` the cell's start base, ``optimize.variables`` and
    ``bounds`` its own, the rest the cell's); ``relative_to`` the parent's name or None and
    ``offset`` ``(4, 4)`` (station in the parent's frame) with it."""

    name: str
    job: Job
    relative_to: str | None = None
    offset: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Cell:
    """A loaded cell job (SI). ``stations`` in stacking order (a parent before the stations
    tied to it; otherwise the visiting order); ``visit`` their indices in the visiting order
    (``order:``); ``base2world`` the start base, ``base_variables`` (subset of VARIABLES,
    canonical order) and ``base_bounds`` ``(k, 2)``; ``optimize`` the cell-level settings."""

    file: Path
    name: str
    robot: object
    robot_spec: str
    tool: np.ndarray
    base2world: np.ndarray
    base_variables: tuple
    base_bounds: np.ndarray
    optimize: OptimizeSpec
    stations: list
    visit: list
    data: dict = field(repr=False, default_factory=dict)

    @property
    def n_poses(self):
        return sum(s.job.n_poses for s in self.stations)

    def index(self, name):
        return [s.name for s in self.stations].index(name)


def is_cell_data(data) -> bool:
    return isinstance(data, dict) and "stations" in data


def _read_variables(f, allowed_text):
    given = []
    for v in f.list(min_length=1):
        name = v.string()
        if name not in VARIABLES:
            raise v.error(f"unknown variable '{name}'; expected a subset of {allowed_text}")
        if name in given:
            raise v.error(f"variable '{name}' given twice")
        given.append(name)
    return tuple(x for x in VARIABLES if x in given)


def _read_bounds(f, variables, length, angle):
    out = np.full((len(variables), 2), [-np.inf, np.inf])
    if f is None or f.value is None:
        return out, {}
    f.mapping(allowed=set(VARIABLES))
    bounds = {}
    for var in f.value:
        b = f[var]
        if var not in variables:
            raise b.error(f"bound for '{var}', which is not among the variables ({', '.join(variables) or 'none'})")
        lo, hi = b.vector(2)
        if not lo < hi:
            raise b.error(f"expected [lo, hi] with lo < hi, got [{lo:g}, {hi:g}]")
        unit = length if var in "xyz" else angle
        bounds[var] = (lo * unit, hi * unit)
        out[variables.index(var)] = bounds[var]
    return out, bounds


def cell_from_data(data, file="<job>", job_dir=None):
    """Build a :class:`Cell` from parsed YAML; every error names file, key path and line."""
    file = Path(file)
    job_dir = Path(job_dir) if job_dir is not None else file.parent
    top = Field(data, str(file))
    top.mapping(allowed=CELL_KEYS, required=("robot", "stations"), hints=REQUIRED_HINTS)
    length, angle = read_units(top)
    units = {"length": length, "angle": angle}
    check_job_numbers(top, Units(length, angle))  # the cell-level keys; stations and base below
    for entry in top["stations"].list(min_length=1):
        check_job_numbers(entry, Units(length, angle))
    if top.has("base"):
        check_job_numbers(top["base"], Units(length, angle))
    robot_spec, robot = _read_robot(top["robot"], job_dir)
    tool = read_frame(top["tool"], **units) if top.has("tool") else robot.tool
    if top.has("base") and top.has("base2world"):
        raise top["base2world"].error("give the base either as 'base: {frame: ...}' or as 'base2world', not both")
    base_vars, base_bounds = (), np.zeros((0, 2))
    if top.has("base"):
        bf = top["base"]
        bf.mapping(allowed=BASE_KEYS)
        base2world = read_frame(bf.get("frame"), default=np.eye(4), **units)
        if bf.has("variables"):
            base_vars = _read_variables(bf["variables"], "x, y, z, a, b, c (of base2world)")
        base_bounds, _ = _read_bounds(bf.get("bounds"), base_vars, length, angle)
    else:
        base2world = read_frame(top.get("base2world"), default=np.eye(4), **units)
    of = top.get("optimize")
    if of.value is not None:
        of.mapping(allowed=CELL_OPTIMIZE_KEYS)
    spec = read_optimize(of, **units)
    if spec.objective not in CELL_OBJECTIVES:
        raise of["objective"].error(
            f"objective '{spec.objective}' is not available for cells; expected one of: {', '.join(CELL_OBJECTIVES)}"
        )
    spec = dataclasses.replace(spec, variables=(), bounds={})
    sf = top["stations"]
    entries = sf.list(min_length=1)
    stations, names = [], []
    for entry in entries:
        entry.mapping(allowed=STATION_KEYS, required=("name", "box", "tcp2slot", "frame"), hints=REQUIRED_HINTS)
        name = entry["name"].string()
        if name in names:
            raise entry["name"].error(f"station name '{name}' given twice; expected unique names")
        names.append(name)
    for i, entry in enumerate(entries):
        name = names[i]
        if entry.has("description"):
            entry["description"].string()
        layout, counts, spacing, position2box, position_index = _read_box(entry["box"], length)
        tcp2slot = read_frame(entry["tcp2slot"], **units)
        op_names, op_tcp2slot, op_tool_axis = _read_operations(entry.get("operations"), tcp2slot, **units)
        for k, axis in enumerate(op_tool_axis):
            if axis is not None:  # the cell optimiser has no closed-form q6 step (optimize/cell.py)
                key = entry["operations"].list()[k]["tool_axis"]
                raise key.error("tool_axis is not supported in a cell's stations yet; use it in a single-station job")
        configuration = _read_configuration(entry.get("configuration"))
        frame = read_frame(entry["frame"], **units)
        parent = None
        if entry.has("relative_to"):
            parent = entry["relative_to"].string()
            if parent not in names or parent == name:
                raise entry["relative_to"].error(
                    f"unknown station '{parent}'; expected another station's name ({', '.join(n for n in names if n != name)})"
                )
        variables, bounds = (), {}
        if entry.has("optimize"):
            o = entry["optimize"]
            o.mapping(allowed={"variables", "bounds"})
            if o.has("variables"):
                if parent is not None:
                    raise o["variables"].error(
                        f"a station relative_to '{parent}' moves with it (a fixed offset); it has no variables of its own"
                    )
                variables = _read_variables(o["variables"], "x, y, z, a, b, c")
            _, bounds = _read_bounds(o.get("bounds"), variables, length, angle)
        n_ops = len(op_names)
        slot2box = (position2box[:, None] @ op_tcp2slot[None]).reshape(-1, 4, 4)
        job = Job(
            file=file,
            name=name,
            robot=robot,
            robot_spec=robot_spec,
            tool=np.asarray(tool, dtype=float),
            tool_given=top.has("tool"),
            base2world=base2world,
            box2world=frame,
            configuration=configuration,
            layout=layout,
            counts=counts,
            spacing=spacing,
            position2box=position2box,
            position_index=position_index,
            tcp2slot=tcp2slot,
            operation_names=op_names,
            op_tcp2slot=op_tcp2slot,
            slot2box=slot2box,
            index=np.repeat(position_index, n_ops, axis=0),
            operation=np.tile(np.arange(n_ops), position2box.shape[0]),
            optimize=dataclasses.replace(spec, variables=variables, bounds=bounds),
            data=entry.value,
        )
        stations.append(Station(name, job, parent, frame if parent is not None else None))
    total = sum(st.job.n_poses for st in stations)
    if total > max_poses():
        raise sf.error(
            f"expected at most {max_poses():,} poses over all stations, got {total:,}; set {MAX_POSES_ENV} to raise the limit"
        )
    # tied stations: absolute start frames, cycles refused
    by_name = {s.name: s for s in stations}
    for s in stations:
        seen, cur = [s.name], s
        while cur.relative_to is not None:
            if cur.relative_to in seen:
                raise sf.error(f"relative_to forms a cycle: {' -> '.join(seen + [cur.relative_to])}")
            seen.append(cur.relative_to)
            cur = by_name[cur.relative_to]
    resolved = {}

    def absolute(s):
        if s.name not in resolved:
            resolved[s.name] = s.job.box2world if s.relative_to is None else absolute(by_name[s.relative_to]) @ s.offset
        return resolved[s.name]

    stations = [dataclasses.replace(s, job=s.job.with_frame(absolute(s))) for s in stations]
    # visiting order
    visit_names = names
    if top.has("order"):
        of_ = top["order"]
        given = [v.string() for v in of_.list(min_length=1)]
        for j, n in enumerate(given):
            if n not in names:
                raise of_[j].error(f"unknown station '{n}'; expected one of: {', '.join(names)}")
        if sorted(given) != sorted(names):
            missing = [n for n in names if n not in given]
            twice = sorted({n for n in given if given.count(n) > 1})
            what = f"missing {', '.join(missing)}" if missing else f"given twice: {', '.join(twice)}"
            raise of_.error(f"expected every station once in the visiting order ({what})")
        visit_names = given
    # stacking order: the visiting order with every parent before its tied stations
    stack = []

    def place(n):
        if n in stack:
            return
        if by_name[n].relative_to is not None:
            place(by_name[n].relative_to)
        stack.append(n)

    for n in visit_names:
        place(n)
    ordered = [next(s for s in stations if s.name == n) for n in stack]
    visit = [stack.index(n) for n in visit_names]
    name = top["name"].string() if top.has("name") else file.stem
    if top.has("description"):
        top["description"].string()
    return Cell(
        file=file,
        name=name,
        robot=robot,
        robot_spec=robot_spec,
        tool=np.asarray(tool, dtype=float),
        base2world=base2world,
        base_variables=base_vars,
        base_bounds=base_bounds,
        optimize=spec,
        stations=ordered,
        visit=visit,
        data=data,
    )


def load_cell(path):
    path = Path(path)
    return cell_from_data(load_yaml(path), file=path)


def parse_cell(text, file="<job>", job_dir="."):
    return cell_from_data(parse_yaml(text, file=file), file=file, job_dir=job_dir)


def maybe_load_cell(path):
    """The :class:`Cell` of a job file with ``stations:``, else None (a classic job: load it
    with :func:`cellplace.job.load_job`)."""
    data = load_yaml(Path(path))
    return cell_from_data(data, file=Path(path)) if is_cell_data(data) else None


# --------------------------------------------------------------------------------------
# optimisation


def _params(frame):
    xyz, abc = tf.xyzabc_from_frame(frame)
    return np.concatenate([xyz, abc])


def cell_problem(cell):
    """The :class:`~cellplace.optimize.cell.CellProblem` of a cell (stations in stacking order)."""
    from .optimize.cell import CellProblem, StationSpec, free_indices

    specs = []
    for s in cell.stations:
        spec = s.job.optimize
        p0 = _params(s.offset if s.relative_to is not None else s.job.box2world)
        parent = None if s.relative_to is None else cell.index(s.relative_to)
        specs.append(
            StationSpec(
                s.name,
                s.job.slot2box,
                s.job.configuration,
                p0,
                free_indices(spec.variables),
                spec.bounds_array(),
                parent,
            )
        )
    spec = cell.optimize
    return CellProblem(
        cell.robot,
        cell.tool,
        _params(cell.base2world),
        free_indices(cell.base_variables),
        cell.base_bounds,
        specs,
        angle_scale=spec.angle_scale,
        min_margin=spec.min_margin,
        smoothing=spec.smoothing or None,
    )


def optimize_cell_job(cell, solver=None, objective=None, progress=None):
    """Optimise a cell: a :class:`~cellplace.optimize.cell.CellResult`."""
    from .optimize.cell import optimize_cell

    spec = cell.optimize
    return optimize_cell(
        cell_problem(cell),
        solver=solver or spec.solver,
        objective=objective or spec.objective,
        maxiter=spec.max_iterations,
        progress=progress,
    )


# --------------------------------------------------------------------------------------
# check


@dataclass(eq=False)
class CellCheck:
    """The exact check of every station at ``base2world`` and ``station2world`` (stacking
    order): ``results`` one :class:`~cellplace.check.CheckResult` per station; ``verified``
    per station (:func:`cellplace.check.verify`)."""

    cell: Cell
    base2world: np.ndarray
    results: list
    verified: list

    @property
    def feasible(self):
        return all(self.verified)

    @property
    def n(self):
        return sum(r.n for r in self.results)

    @property
    def n_feasible(self):
        return sum(r.n_feasible for r in self.results)


def check_cell(cell, base2world=None, station2world=None):
    """Check every station of ``cell`` (default: the start frames) -> :class:`CellCheck`."""
    base = cell.base2world if base2world is None else np.asarray(base2world, dtype=float)
    results, ok = [], []
    for i, s in enumerate(cell.stations):
        frame = s.job.box2world if station2world is None else station2world[i]
        job = dataclasses.replace(s.job, base2world=base)
        r = chk.check(job, box2world=frame)
        results.append(r)
        ok.append(chk.verify(job, r))
    return CellCheck(cell, base, results, ok)


def _worst_margin_deg(res):
    i = res.worst_margin_pose()
    return None if i is None else float(rad_to_deg(float(res.margin_min[i])))


def cell_check_document(checked):
    """The ``check --json`` document of a cell: the base and, in visiting order, one
    ``stations`` entry per station (the classic check document plus ``name``,
    ``relative_to``, ``worst_margin_deg``)."""
    from .documents import check_document
    from .fileio import to_jsonable

    cell = checked.cell
    stations = []
    for i in cell.visit:
        s, r = cell.stations[i], checked.results[i]
        doc = {"name": s.name, "relative_to": s.relative_to}
        doc.update(check_document(r))
        doc["feasible"] = bool(checked.verified[i])
        doc["worst_margin_deg"] = _worst_margin_deg(r)
        doc["variables"] = list(s.job.optimize.variables)
        stations.append(doc)
    return to_jsonable(
        {
            "job": str(cell.file),
            "robot": cell.robot.name,
            "cell": True,
            "feasible": checked.feasible,
            "n_poses": checked.n,
            "n_feasible": checked.n_feasible,
            "base": {"frame": frame_dict(checked.base2world), "variables": list(cell.base_variables)},
            "order": [cell.stations[i].name for i in cell.visit],
            "index_base": 0,
            "stations": stations,
        }
    )


def cell_optimize_document(cell, out, before, after):
    """The ``optimize --json`` document of a cell: :func:`cell_check_document` at the optimum
    plus the solver's figures, ``initial_base`` and each station's ``initial_frame``."""
    r = out.result
    doc = cell_check_document(after)
    for st, i in zip(doc["stations"], cell.visit):
        st["initial_frame"] = frame_dict(cell.stations[i].job.box2world)
        st["n_feasible_initial"] = before.results[i].n_feasible
    doc.update(
        {
            "solver": r.solver,
            "iterations": int(r.nit),
            "evaluations": int(r.nfev),
            "objective": _objective(r),
            "distance_to_initial_mm": float(m_to_mm(r.distance)),
            "angle_scale_mm_per_rad": float(m_to_mm(cell.optimize.angle_scale)),
            "seconds": float(r.seconds),
            "initial_base": frame_dict(cell.base2world),
            "message": str(r.message),
            "success": bool(r.success),
            "phases": list(r.phases),
        }
    )
    return doc


def _objective(r):
    """The cell result's criterion in file units: ``{name, value, unit}``."""
    if r.objective == "nearest":
        return {"name": r.objective, "value": float(m_to_mm(r.fun)), "unit": "mm"}
    if r.objective == "margin":
        return {"name": r.objective, "value": float(rad_to_deg(r.fun)), "unit": "deg"}
    if r.objective == "feasibility":
        return {"name": r.objective, "value": float(r.fun / MM2), "unit": "mm^2"}
    return {"name": r.objective, "value": float(r.fun), "unit": ""}


# --------------------------------------------------------------------------------------
# files


def cell_yaml(cell, base2world, station2world, out_dir):
    """``result.yaml`` of a cell: the cell with the base frame and every free station's
    frame replaced (tied stations keep their offsets); robot paths relative to ``out_dir``."""
    import yaml

    data = _plain(cell.data)
    units = read_units(Field(cell.data, str(cell.file)))
    base = dict(data.get("base") or {})
    if "base2world" in data:
        data["base2world"] = frame_yaml(base2world, *units)
    else:
        base["frame"] = frame_yaml(base2world, *units)
        data["base"] = base
    by_name = {s.name: (s, station2world[i]) for i, s in enumerate(cell.stations)}
    for entry in data["stations"]:
        s, frame = by_name[entry["name"]]
        if s.relative_to is None:
            entry["frame"] = frame_yaml(frame, *units)
    if is_path_spec(cell.robot_spec):
        robot_path = Path(cell.robot_spec)
        if not robot_path.is_absolute():
            robot_path = (Path(cell.file).parent / robot_path).resolve()
        data["robot"] = Path(os.path.relpath(robot_path, Path(out_dir).resolve())).as_posix()
    header = f"# Written by cellplace from {Path(cell.file).as_posix()}: the same cell with the base and station frames replaced.\n"
    return header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, allow_unicode=True)


def cell_csv_rows(checked):
    """``poses.csv`` of a cell: a ``station`` column, then :data:`cellplace.check.CSV_COLUMNS`,
    stations in visiting order."""
    rows = []
    for i in checked.cell.visit:
        name = checked.cell.stations[i].name
        rows += [[name, *row] for row in chk.csv_rows(checked.results[i])]
    return rows


def write_cell_outputs(out_dir, cell, out, before, after):
    """``result.yaml``, ``poses.csv`` and ``plan.png`` of a cell (whole or not at all)."""
    from . import plots
    from .fileio import staged_directory, write_csv_text

    out_dir = Path(out_dir)
    with staged_directory(out_dir) as stage:
        stage.path("result.yaml").write_text(
            cell_yaml(cell, out.base2world, out.station2world, out_dir), encoding="utf-8"
        )
        write_csv_text(stage.path("poses.csv"), ("station", *chk.CSV_COLUMNS), cell_csv_rows(after))
        plots.cell_plan(stage.path("plan.png"), before, after)
    return stage.written


def station_line(checked, i):
    """One text line of a station's check (mm, deg)."""
    s, r = checked.cell.stations[i], checked.results[i]
    d = frame_dict(r.box2world)
    w = _worst_margin_deg(r)
    tied = f", relative_to {s.relative_to}" if s.relative_to else ""
    return (
        f"station {s.name}{tied}: {'feasible' if checked.verified[i] else 'NOT feasible'}, "
        f"{r.n_feasible}/{r.n} poses, configuration {r.configuration} ({CONFIG_NAMES[r.configuration]}), "
        f"worst margin {'-' if w is None else f'{w:.2f} deg'}, frame xyz ({' '.join(f'{v:.1f}' for v in d['xyz'])}) mm "
        f"abc ({' '.join(f'{v:.2f}' for v in d['abc'])}) deg"
    )


def base_line(base2world, variables):
    d = frame_dict(base2world)
    free = f"free {', '.join(variables)}" if variables else "fixed"
    return (
        f"robot base ({free}): xyz ({' '.join(f'{v:.1f}' for v in d['xyz'])}) mm, "
        f"abc ({' '.join(f'{v:.2f}' for v in d['abc'])}) deg"
    )


def refuse_options(cell, **given):
    """An InputError for command-line options a cell job does not take."""
    for name, value in given.items():
        if value is not None:
            raise InputError(
                cell.file, f"(option --{name})", f"--{name} is not for a cell job: each station has its own {name}"
            )


# --------------------------------------------------------------------------------------
# the files of ``optimize --out DIR`` with report.md (alone and in a batch)


def write_cell_files(out_dir, cell, out, before, after, plots=True, timing=True, stamp=None):
    """``result.yaml``, ``poses.csv``, ``report.md`` (:func:`cellplace.report.cell_report_markdown`)
    and, with ``plots``, ``plan.png`` of a cell, whole or not at all. ``timing=False`` leaves the
    seconds out of report.md; ``stamp`` (``--stamp``) dates result.yaml's header."""
    from .fileio import staged_directory, write_csv_text
    from .report import cell_report_markdown

    out_dir = Path(out_dir)
    with staged_directory(out_dir) as stage:
        text = cell_yaml(cell, out.base2world, out.station2world, out_dir)
        if stamp:
            head, _, rest = text.partition("\n")
            text = f"{head}\n# generated: {stamp}\n{rest}"
        stage.path("result.yaml").write_text(text, encoding="utf-8")
        write_csv_text(stage.path("poses.csv"), ("station", *chk.CSV_COLUMNS), cell_csv_rows(after))
        names = []
        if plots:
            from . import plots as draw

            draw.cell_plan(stage.path("plan.png"), before, after)
            names = ["plan.png"]
        stage.path("report.md").write_text(
            cell_report_markdown(cell, out, before, after, plot_files=names, timing=timing), encoding="utf-8"
        )
    return stage.written
