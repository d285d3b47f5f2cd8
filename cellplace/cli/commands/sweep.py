"""``cellplace sweep``: the TCP on a straight line through the workspace boundary (the paper's Fig. 3)."""

from __future__ import annotations

import click

from ..options import (
    config_option,
    frame_option,
    json_option,
    make_out_dir,
    out_option,
    smoothing_option,
    steps_option,
    tool_option,
)
from ..render import echo_written, emit_json, fmt, print_table

__all__ = ["command"]


def _keep_text(f):
    """Keep the text of the option just declared (``--from``) in ``ctx.meta``: the summary line shows
    the angles as given (``0 180 0``), not the matrix's read-back (``-180 0 -180``, the same frame)."""
    param = f.__click_params__[-1]
    parse = param.callback

    def callback(ctx, p, value):
        ctx.meta[f"cellplace.sweep.{p.name}"] = value
        return parse(ctx, p, value)

    param.callback = callback
    return f


def given_abc(text, frame):
    """The a, b, c (deg) of ``text`` ("x y z a b c" as typed), or the frame's read-back if not given."""
    from ...job import frame_dict

    parts = str(text or "").replace(",", " ").split()
    if len(parts) == 6:
        return [float(v) + 0.0 for v in parts[3:]]
    return frame_dict(frame)["abc"]


@click.command(name="sweep")
@click.argument("robot_spec", metavar="ROBOT")
@_keep_text
@frame_option(
    "--from", dest="frame_from", required=True, help="start: TCP frame 'x y z a b c' (mm, deg) in the robot base frame"
)
@frame_option(
    "--to",
    dest="frame_to",
    required=True,
    position_only=True,
    help="end: TCP position 'x y z' (mm); a b c, if given, are ignored: the orientation of --from is kept",
)
@steps_option()
@config_option(help="configuration 0..7 or a name (e.g. front-up-noflip); default 0")
@smoothing_option
@tool_option
@out_option("write DIR/sweep.csv and the plots sweep_joints.png, sweep_elbow_zoom.png")
@json_option
def command(robot_spec, frame_from, frame_to, steps, config, eps, tool, out_dir, as_json):
    """The TCP on a straight line through the workspace boundary: joints and v along it.

    The TCP moves from --from to --to (mm, deg, robot base frame) with the
    orientation of --from; at each of --steps samples the virtual backward transform
    in one configuration gives the joints (deg) and v (mm: 0 inside the workspace,
    + = the forearm must grow), exactly and with the smoothing the optimiser uses.
    Prints where the WCP crosses the workspace boundary, the largest v, the largest
    TCP distortion of the smoothing and each joint's range; with --out writes a CSV
    and the plots of the paper's Fig. 3.

    \b
    Examples (the paper's Fig. 3: boundary at x = sqrt(680^2 - 315^2) = 602.6 mm):
      cellplace sweep weiss-6r --from "500 0 215 0 180 0" --to "1300 0 215 0 180 0" --out out/fig3
      cellplace sweep kuka-kr6-r700-sixx --from "300 0 400 0 180 0" --to "900 0 400" --json
    """
    import numpy as np

    from ...documents import sweep_document
    from ...job import frame_dict
    from ...kinematics import CONFIG_NAMES
    from ...robot import load_robot
    from ...sweep import max_distortion, sweep, sweep_crossings
    from ...units import m_to_mm, rad_to_deg

    robot = load_robot(robot_spec)
    config = 0 if config is None else config
    if np.linalg.norm(frame_to[:3, 3] - frame_from[:3, 3]) < 1e-9:
        raise click.BadParameter("the same position as --from; expected a line of positive length", param_hint="--to")
    sw = sweep(robot, frame_from, frame_to, steps=steps, configuration=config, eps=eps, tool=tool)
    crossings = sweep_crossings(robot, frame_from, frame_to, sw, tool=tool)
    written = []
    if out_dir:
        from ... import report

        written = report.write_sweep_outputs(make_out_dir(out_dir), sw)
    if as_json:
        doc = sweep_document(sw, frame_from, frame_to, crossings)
        if out_dir:
            doc["files"] = [str(p) for p in written]
        emit_json(doc)
        return

    d0, d1 = frame_dict(frame_from), frame_dict(frame_to)
    xyz = " ".join(fmt(v, 1) for v in d0["xyz"])
    abc = " ".join(
        fmt(v, 2) for v in given_abc(click.get_current_context().meta.get("cellplace.sweep.frame_from"), frame_from)
    )
    click.echo(
        f"{robot.name}, configuration {config} ({CONFIG_NAMES[config]}): TCP from ({xyz}) to "
        f"({' '.join(fmt(v, 1) for v in d1['xyz'])}) mm, abc ({abc}) deg, {steps} samples, smoothing eps {eps:g}"
    )
    if crossings:
        for c in crossings:
            p = " ".join(fmt(v, 1) for v in m_to_mm(c["tcp"]))
            what = "leaves" if c["leaves"] else "enters"
            click.echo(f"boundary: the WCP {what} the workspace at s = {m_to_mm(c['s']):.1f} mm, TCP ({p}) mm")
    else:
        inside = bool(np.all(np.abs(sw.v) <= 0)) and bool(np.all(sw.lateral <= 0))
        click.echo(f"boundary: not crossed (the whole line is {'inside' if inside else 'outside'} the workspace)")
    i_v = int(np.argmax(np.abs(sw.v)))
    dist, dist_s = max_distortion(sw, crossings)
    v_max, s_v = m_to_mm(sw.v[i_v]), m_to_mm(sw.s[i_v])
    click.echo(f"max |v|: {abs(v_max):.1f} mm (v = {v_max:+.1f} mm at s = {s_v:.1f} mm)")
    click.echo(
        f"max smoothing distortion (eps {eps:g}): {m_to_mm(dist):.3g} mm at the TCP, s = {m_to_mm(dist_s):.3f} mm "
        "(the optimiser's smoothed transform vs the exact one)"
    )
    q = rad_to_deg(sw.q)
    rows = []
    for j in range(6):
        lo, hi = float(q[:, j].min()), float(q[:, j].max())
        rows.append([f"q{j + 1}", fmt(lo, 3), fmt(hi, 3), fmt(hi - lo, 3), "deg", "constant" if hi - lo < 1e-6 else ""])
    v = m_to_mm(sw.v)
    rows.append(["v", fmt(v.min(), 3), fmt(v.max(), 3), fmt(v.max() - v.min(), 3), "mm", ""])
    print_table(
        ["axis", "min", "max", "range", "unit", "note"],
        rows,
        title="Ranges along the line (exact transform)",
        justify=["left", "right", "right", "right", "left", "left"],
    )
    echo_written(written)
