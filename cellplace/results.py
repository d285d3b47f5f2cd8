"""Results a cell-design repository keeps: ``result.yaml``, ``optimize --update JOB``, the tool's source.

* :func:`result_yaml`: the text of ``optimize --out DIR``'s ``result.yaml``: the job
  with ``frame`` = the optimum, rounded to 1e-6 mm and 1e-7 deg (in the file's
  ``units:``), a header comment with the cellplace version, the first 16 hex digits
  of the sha256 of the job file's bytes and the box frame relative to the robot base
  (a comment: the job loader refuses unknown keys, and a comment needs no schema).
  No date unless ``stamp`` is given: two runs of the same job write the same bytes.
  A robot given as a path to a built-in robot file is written by its name.
* :func:`update_job_text`: the job file's text with only its ``frame`` value(s)
  replaced, in the form they had (the string ``"x y z a b c"``, a flow mapping
  ``{xyz: [...], abc: [...]}`` or a block mapping with flow or block lists), every
  other byte kept. Uses ruamel.yaml (the ``update`` extra) to find where the frame
  is; :func:`update_job_file` checks the updated text and writes it atomically.
* :func:`tool_source` / :func:`tool_text`: where the job's tool comes from
  (``job``, ``robot`` or ``flange``) and one line saying so.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from . import transforms as tf
from .errors import InputError
from .units import DEG, MM

__all__ = [
    "ABC_DIGITS_DEG",
    "XYZ_DIGITS_MM",
    "job_hash",
    "keep_cell_outputs",
    "moved_frames",
    "result_yaml",
    "tool_source",
    "tool_text",
    "update_cell_file",
    "update_cell_text",
    "update_job_file",
    "update_job_text",
]

#: decimals of the frame in result.yaml and in an updated job: 1e-6 mm, 1e-7 deg
XYZ_DIGITS_MM = 6
ABC_DIGITS_DEG = 7

INSTALL_HINT = "optimize --update needs ruamel.yaml; install it with: pip install 'cellplace[update]'"


def job_hash(path):
    """The first 16 hex digits of the sha256 of the file's bytes (None when it cannot be read)."""
    import hashlib  # not at import: ~3 ms of start-up for "check", which never hashes

    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]
    except OSError:
        return None


def _digits(unit, base_unit, base_digits):
    """Decimals for values in ``unit`` so that the rounding step is at most ``10**-base_digits`` of ``base_unit``."""
    return base_digits + max(0, math.ceil(math.log10(unit / base_unit) - 1e-12))


def _rounded_frame(frame, length=MM, angle=DEG):
    """``(xyz, abc)`` lists of a frame in file units, rounded to 1e-6 mm and 1e-7 deg, no -0.0."""
    xyz, abc = tf.xyzabc_from_frame(np.asarray(frame, dtype=float))
    dx, da = _digits(length, MM, XYZ_DIGITS_MM), _digits(angle, DEG, ABC_DIGITS_DEG)
    return (
        [round(float(v), dx) + 0.0 for v in np.asarray(xyz) / length],
        [round(float(v), da) + 0.0 for v in np.asarray(abc) / angle],
        (dx, da),
    )


def _builtin_name(job):
    """The robot's built-in name when the job names it or points at a built-in robot file, else None."""
    from .robot import builtin_dir, is_path_spec

    spec = str(job.robot_spec)
    if not is_path_spec(spec):
        return spec
    path = Path(spec)
    if not path.is_absolute():
        path = Path(job.file).parent / path
    try:
        if path.resolve().parent == builtin_dir().resolve() and path.suffix == ".yaml":
            return path.stem
    except OSError:
        return None
    return None


def _robot_value(job, out_dir):
    """The ``robot:`` value of result.yaml: the built-in name, else a path relative to ``out_dir``."""
    name = _builtin_name(job)
    if name is not None:
        return name
    robot_path = Path(job.robot_spec)
    if not robot_path.is_absolute():
        robot_path = (Path(job.file).parent / robot_path).resolve()
    try:
        return Path(os.path.relpath(robot_path, Path(out_dir).resolve())).as_posix()
    except ValueError:  # different drives (Windows)
        return str(robot_path)


def _num(v, digits):
    """``v`` with at most ``digits`` decimals, trailing zeros dropped, never ``-0``."""
    text = f"{round(float(v), digits) + 0.0:.{digits}f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def result_yaml(job, frame, configuration, out_dir, stamp=None):
    """The text of ``result.yaml`` for the optimum ``frame`` (4, 4) in ``configuration`` (0..7).

    ``out_dir``: where it will be written (a robot path is made relative to it).
    ``stamp``: a date text for the header (only with ``--stamp``; None: no date, so
    two runs write the same bytes).
    """
    import yaml

    from . import __version__
    from .job import _plain
    from .kinematics import CONFIG_NAMES
    from .schema import Field
    from .units import read_units

    length, angle = read_units(Field(job.data, str(job.file)))
    xyz, abc, _ = _rounded_frame(frame, length, angle)
    data = _plain(job.data)
    data["robot"] = _robot_value(job, out_dir)
    data["frame"] = {"xyz": xyz, "abc": abc}
    data["configuration"] = CONFIG_NAMES[configuration]
    box2base = tf.invert(job.base2world) @ np.asarray(frame, dtype=float)
    bxyz, babc, _ = _rounded_frame(box2base)
    digest = job_hash(job.file) or "unreadable"
    builtin = _builtin_name(job)
    lines = [
        f"# Written by cellplace {__version__} (optimize) from {Path(job.file).as_posix()} "
        f"(sha256 of its content: {digest}): the same job with the box frame replaced by the optimum.",
        f"# robot: {builtin + ' (built in)' if builtin else data['robot']}; configuration {configuration} "
        f"({CONFIG_NAMES[configuration]}); frame rounded to 1e-{XYZ_DIGITS_MM} mm and 1e-{ABC_DIGITS_DEG} deg.",
        "# The box frame relative to the robot base, inv(base2world) * frame (for reading; not read back):",
        f"#   box2base: {{xyz: [{', '.join(_num(v, XYZ_DIGITS_MM) for v in bxyz)}], "
        f"abc: [{', '.join(_num(v, ABC_DIGITS_DEG) for v in babc)}]}}  # mm, deg",
    ]
    if stamp:
        lines.append(f"# generated: {stamp}")
    return "\n".join(lines) + "\n" + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, allow_unicode=True)


# --------------------------------------------------------------------------------------
# optimize --update JOB


def _ruamel():
    try:
        from ruamel.yaml import YAML
    except ImportError:
        raise InputError("--update", "(option)", INSTALL_HINT) from None
    return YAML(typ="rt")


def _scalar_end(line, col):
    """The end column of the YAML scalar starting at ``line[col]`` (quoted or plain, on one line)."""
    quote = line[col] if col < len(line) else ""
    if quote in ("'", '"'):
        i = col + 1
        while i < len(line):
            if quote == '"' and line[i] == "\\":
                i += 2
                continue
            if line[i] == quote:
                if quote == "'" and line[i + 1 : i + 2] == "'":
                    i += 2
                    continue
                return i + 1
            i += 1
        return None
    end = len(line.rstrip("\r\n"))
    hash_at = line.find(" #", col)
    if hash_at >= 0:
        end = hash_at
    return len(line[:end].rstrip())  # block context only: flow collections are rewritten whole


def _bracket_end(line, col, open_, close):
    """The column after the bracket matching ``line[col] == open_`` on the same line, or None."""
    depth = 0
    for i in range(col, len(line)):
        if line[i] == open_:
            depth += 1
        elif line[i] == close:
            depth -= 1
            if depth == 0:
                return i + 1
    return None


def _load_rt(text, file):
    yaml = _ruamel()
    try:
        return yaml.load(text)
    except Exception as err:  # noqa: BLE001 - ruamel's error types; the job loader has read the file already
        raise InputError(file, "(file)", f"cannot read for --update: {str(err).splitlines()[0]}") from None


def _apply_edits(lines, edits):
    for line, col, end, rep in sorted(edits, key=lambda e: (e[0], e[1]), reverse=True):
        if line >= len(lines):
            lines.append(rep)
        elif col == 0 and end == 0 and rep.endswith("\n"):
            lines.insert(line, rep)
        else:
            lines[line] = lines[line][:col] + rep + lines[line][end:]
    return "".join(lines)


def _frame_edits(mapping, key, lines, frame, length, angle, file, key_path):
    """The edits ``(line, start col, end col, replacement)`` that put ``frame`` (4, 4) into
    ``mapping[key]`` (a ruamel mapping of the file whose ``lines`` are given) in its own form."""
    xyz, abc, (dx, da) = _rounded_frame(frame, length, angle)
    new = {"xyz": [_num(v, dx) for v in xyz], "abc": [_num(v, da) for v in abc]}
    edits = []

    def cannot(what):
        return InputError(file, key_path, f"cannot rewrite in place ({what}); expected {FORMS}")

    value = mapping[key]
    if isinstance(value, str):
        line, col = mapping.lc.value(key)
        if mapping.fa.flow_style() and lines[line][col : col + 1] not in ("'", '"'):
            raise cannot("a plain string inside a flow mapping")  # its end is not the line's
        end = _scalar_end(lines[line], col)
        if end is None:
            raise cannot("a string over several lines")
        old = lines[line][col:end]
        quote = old[0] if old[:1] in ("'", '"') else ""
        sep = ", " if "," in old else " "  # "x, y, z, ..." keeps its commas
        edits.append((line, col, end, quote + sep.join(new["xyz"] + new["abc"]) + quote))
    elif isinstance(value, dict):
        if value.fa.flow_style():
            line, col = mapping.lc.value(key)
            end = _bracket_end(lines[line], col, "{", "}")
            if end is None:
                raise cannot("a flow mapping over several lines")
            keys = [k for k in value if k in ("xyz", "abc")] + [k for k in ("xyz", "abc") if k not in value]
            body = ", ".join(f"{k}: [{', '.join(new[k])}]" for k in keys)
            edits.append((line, col, end, "{" + body + "}"))
        else:
            for part in ("xyz", "abc"):
                if part not in value:
                    if all(v == "0" for v in new[part]):
                        continue
                    kline, kcol = value.lc.key(next(iter(value)))
                    last = max(_last_line(value, k) for k in value)
                    eol = "\r\n" if lines[last].endswith("\r\n") else "\n"
                    if not lines[last].endswith(("\n", "\r\n")):
                        lines[last] += eol
                    edits.append((last + 1, 0, 0, " " * kcol + f"{part}: [{', '.join(new[part])}]" + eol))
                    continue
                seq = value[part]
                if not isinstance(seq, list) or len(seq) != 3:
                    raise cannot(f"'{part}' is not a list of three numbers")
                if seq.fa.flow_style():
                    line, col = value.lc.value(part)
                    end = _bracket_end(lines[line], col, "[", "]")
                    if end is None:
                        raise cannot(f"'{part}' is a list over several lines")
                    edits.append((line, col, end, f"[{', '.join(new[part])}]"))
                else:
                    for i in range(3):
                        line, col = seq.lc.item(i)
                        end = _scalar_end(lines[line], col)
                        edits.append((line, col, end, new[part][i]))
    else:
        raise cannot("neither a mapping nor a string")
    return edits


def update_job_text(text, file, frame, length=MM, angle=DEG):
    """``text`` (a job file) with only its ``frame`` replaced by ``frame`` (4, 4), in its original form.

    Raises :class:`InputError` (``<file>: frame: ...``) for a frame this cannot
    rewrite in place (a multi-line scalar or flow collection) and when ruamel.yaml is
    missing.
    """
    doc = _load_rt(text, file)
    if not isinstance(doc, dict) or "frame" not in doc:
        raise InputError(file, "frame", "missing; --update writes the optimum into the job's 'frame'")
    lines = text.splitlines(keepends=True)
    edits = _frame_edits(doc, "frame", lines, frame, length, angle, file, "frame")
    return _apply_edits(lines, edits)


#: the frame forms --update rewrites, for messages
FORMS = 'a frame on its own lines: frame: "x y z a b c", frame: {xyz: [...], abc: [...]} or a block mapping'


def _last_line(mapping, key):
    """The last line of ``mapping[key]``'s value (ruamel positions; one-line values)."""
    v = mapping[key]
    if isinstance(v, list) and not v.fa.flow_style() and len(v):
        return v.lc.item(len(v) - 1)[0]
    return mapping.lc.value(key)[0]


def update_job_file(job, frame):
    """Write ``frame`` (4, 4) into ``job``'s file in place, if the updated job checks feasible.

    Returns ``(ok, message, res)``: ``ok`` False (and the file untouched) when the
    updated job, loaded back and checked in its own configuration, is not feasible at
    every pose; ``res`` that check (or None). The file is written atomically.
    """
    from .check import check, verify
    from .fileio import atomic_write
    from .job import parse_job
    from .schema import Field
    from .units import read_units

    path = Path(job.file)
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise InputError(path, "(file)", f"cannot read: {err.strerror or err}") from None
    text = raw.decode("utf-8")
    length, angle = read_units(Field(job.data, str(job.file)))
    updated = update_job_text(text, path, frame, length, angle)
    new_job = parse_job(updated, file=path, job_dir=path.parent)
    res = check(new_job)
    if not verify(new_job, res):
        return (
            False,
            f"not updated: the job with the new frame is not feasible in its configuration "
            f"{new_job.configuration} ({new_job.configuration_name}): {res.summary(max_items=3)}",
            res,
        )
    if updated == text:
        return True, f"{path}: frame unchanged", res
    atomic_write(path, updated.encode("utf-8"))
    return True, f"updated {path}: frame", res


# --------------------------------------------------------------------------------------
# optimize --update CELL: the base's and every free station's frame


def moved_frames(cell):
    """The frames ``optimize --update`` rewrites in a cell file: ``"base"`` when the base has
    variables, and the index (stacking order) of every station with variables of its own (a
    station ``relative_to`` another keeps its offset; a fixed station does not move)."""
    out = ["base"] if cell.base_variables else []
    return out + [i for i, s in enumerate(cell.stations) if s.relative_to is None and s.job.optimize.variables]


def update_cell_text(text, cell, base2world, station2world):
    """``text`` (the cell's file) with only the numbers of the frames that moved replaced
    (:func:`moved_frames`: ``base.frame`` and each free station's ``frame``, in their own
    form, every other byte kept). A base without ``frame`` gets one line ``frame: {xyz: [...],
    abc: [...]}`` before its first key (a block mapping; a flow mapping is refused)."""
    from .schema import Field
    from .units import read_units

    file = cell.file
    length, angle = read_units(Field(cell.data, str(file)))
    doc = _load_rt(text, file)
    lines = text.splitlines(keepends=True)
    edits = []
    moved = moved_frames(cell)
    if "base" in moved:
        base = doc["base"]
        if "frame" in base:
            edits += _frame_edits(base, "frame", lines, base2world, length, angle, file, "base.frame")
        elif base.fa.flow_style() or not len(base):
            raise InputError(
                file, "base", "cannot add a 'frame' to this base in place; give it one (e.g. frame: {xyz: [0, 0, 0]})"
            )
        else:
            line, col = base.lc.key(next(iter(base)))
            xyz, abc, (dx, da) = _rounded_frame(base2world, length, angle)
            eol = "\r\n" if lines[line].endswith("\r\n") else "\n"
            body = (
                f"frame: {{xyz: [{', '.join(_num(v, dx) for v in xyz)}], abc: [{', '.join(_num(v, da) for v in abc)}]}}"
            )
            edits.append((line, 0, 0, " " * col + body + eol))
    entries = doc["stations"]
    names = [e.get("name") for e in entries]
    for i in moved:
        if i == "base":
            continue
        k = names.index(cell.stations[i].name)
        edits += _frame_edits(entries[k], "frame", lines, station2world[i], length, angle, file, f"stations[{k}].frame")
    return _apply_edits(lines, edits)


def update_cell_file(cell, base2world, station2world):
    """Write the moved frames (:func:`moved_frames`) into the cell's file in place, if the
    updated cell checks feasible (:func:`cellplace.cell.check_cell`, every station verified).

    Returns ``(ok, message, checked)``: ``ok`` False (and the file byte for byte untouched)
    when the updated cell, loaded back, is not feasible; ``checked`` that check. The file is
    written atomically."""
    from .cell import check_cell, parse_cell
    from .fileio import atomic_write

    path = Path(cell.file)
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise InputError(path, "(file)", f"cannot read: {err.strerror or err}") from None
    text = raw.decode("utf-8")
    updated = update_cell_text(text, cell, base2world, station2world)
    new_cell = parse_cell(updated, file=path, job_dir=path.parent)
    checked = check_cell(new_cell)
    if not checked.feasible:
        bad = [new_cell.stations[i].name for i in new_cell.visit if not checked.verified[i]]
        return (
            False,
            f"not updated: the cell with the new frames is not feasible ({checked.n_feasible}/{checked.n} poses "
            f"feasible; station {', '.join(bad)} NOT feasible)",
            checked,
        )
    what = ", ".join("base.frame" if i == "base" else f"station {cell.stations[i].name}" for i in moved_frames(cell))
    if updated == text:
        return True, f"{path}: frames unchanged", checked
    atomic_write(path, updated.encode("utf-8"))
    return True, f"updated {path}: {what}", checked


# --------------------------------------------------------------------------------------
# the tool


def tool_source(job):
    """``job`` (the job's ``tool``), ``robot`` (the robot file's default tool) or ``flange`` (none)."""
    if job.tool_given:
        return "job"
    if not np.allclose(job.robot.tool, np.eye(4), atol=1e-12):
        return "robot"
    return "flange"


def _tool_frame_text(tool):
    xyz, abc = tf.xyzabc_from_frame(np.asarray(tool, dtype=float))
    xyz_mm = np.asarray(xyz) / MM
    abc_deg = np.asarray(abc) / DEG
    if np.allclose(abc_deg, 0, atol=1e-9) and np.allclose(xyz_mm[:2], 0, atol=1e-9):
        return f"{_num(xyz_mm[2], 3)} mm along flange z"
    return (
        f"xyz ({' '.join(_num(v, 3) for v in xyz_mm)}) mm, abc ({' '.join(_num(v, 4) for v in abc_deg)}) deg from the "
        "flange"
    )


def tool_text(job):
    """One line: ``tool: job (...)``, ``tool: robot default (<robot>: ...)`` or ``tool: bare flange (...)``."""
    source = tool_source(job)
    if source == "job":
        return f"tool: the job's ({_tool_frame_text(job.tool)})"
    if source == "robot":
        return f"tool: robot default ({job.robot.name}: {_tool_frame_text(job.tool)}; the job has no 'tool')"
    return "tool: bare flange (no tool in the job or the robot file)"


# --------------------------------------------------------------------------------------
# optimize --export / --update


def rounded_frame(frame):
    """``frame`` (4, 4) rounded as in result.yaml (1e-6 mm, 1e-7 deg): what is written is what is checked."""
    xyz, abc, _ = _rounded_frame(frame)
    return tf.frame_from_xyzabc(np.asarray(xyz) * MM, np.asarray(abc) * DEG)


def keep_outputs(job, result, verified, out_dir, formats=(), update=False, stamp=None):
    """``optimize --export FORMAT... --update`` after the optimisation.

    Returns ``({"files": [Path], "messages": [str]}, ok)``; ``ok`` False when an
    export or update was asked for and refused (the optimum is not verified feasible,
    or the updated job does not check feasible): then nothing of it is written.
    """
    out = {"files": [], "messages": []}
    ok = True
    if not formats and not update:
        return out, ok
    if not verified:
        what = " and ".join(w for w, asked in (("export", formats), ("--update", update)) if asked)
        out["messages"].append(f"{what} refused: the optimum is not verified feasible; nothing exported or updated")
        return out, False
    frame = rounded_frame(result.frame)
    if formats:
        from . import export as ex

        generated = stamp or "not stamped (optimize --stamp adds the date)"
        files = {
            fmt: ex.export(job, fmt, box2world=frame, configuration=result.configuration, generated=generated)
            for fmt in dict.fromkeys(formats)
        }
        for fmt, texts in files.items():
            out["files"] += ex.write(texts, Path(out_dir) / fmt)
    if update:
        updated, message, _ = update_job_file(job, frame)
        if updated and message.startswith("updated"):
            out["files"].append(Path(job.file))  # "wrote JOB"
        else:
            out["messages"].append(message)
        ok = ok and updated
    return out, ok


def keep_cell_outputs(cell, out, after, out_dir, formats=(), update=False, stamp=None):
    """``optimize CELL --export FORMAT... --update`` after the optimisation of a cell: ``out`` the
    :class:`~cellplace.optimize.cell.CellResult`, ``after`` its exact check
    (:class:`~cellplace.cell.CellCheck`). As :func:`keep_outputs`: ``({"files", "messages"}, ok)``,
    nothing exported or updated unless the cell optimum is verified feasible."""
    out_files = {"files": [], "messages": []}
    if not formats and not update:
        return out_files, True
    if not after.feasible:
        what = " and ".join(w for w, asked in (("export", formats), ("--update", update)) if asked)
        out_files["messages"].append(
            f"{what} refused: the cell optimum is not verified feasible; nothing exported or updated"
        )
        return out_files, False
    ok = True
    if formats:
        from . import export as ex

        generated = stamp or "not stamped (optimize --stamp adds the date)"
        configurations = list(getattr(out, "configurations", None) or []) or None
        files = {
            fmt: ex.export_cell(cell, fmt, out.base2world, out.station2world, configurations, generated=generated)
            for fmt in dict.fromkeys(formats)
        }
        for fmt, texts in files.items():
            out_files["files"] += ex.write(texts, Path(out_dir) / fmt)
    if update:
        updated, message, _ = update_cell_file(cell, out.base2world, out.station2world)
        if updated and message.startswith("updated"):
            out_files["files"].append(Path(cell.file))
        else:
            out_files["messages"].append(message)
        ok = ok and updated
    return out_files, ok
