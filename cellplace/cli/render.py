"""The one renderer of the command line: tables, numbers, JSON, written files, progress.

* :func:`print_table` (rich with colour on a terminal, aligned plain text otherwise),
  :func:`fmt` (fixed decimals, never ``-0.0``), :func:`frame_cells`;
* :func:`emit_json` / :func:`json_text` / :func:`iter_json` (one strict JSON document
  on stdout, written piece by piece so that a document's lazily built records never
  exist all at once; the documents themselves are built by :mod:`cellplace.documents`);
* :func:`echo_written` (``wrote PATH`` per file), :func:`objective_text` (the
  terminal text of a :func:`cellplace.documents.objective_value` record);
* :class:`Progress`, the optimiser's status line on a terminal's stderr.

Only click is imported at module level; rich and numpy inside the functions.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

__all__ = [
    "OBJECTIVE_TEXT",
    "Progress",
    "echo_written",
    "emit_json",
    "fmt",
    "frame_cells",
    "iter_json",
    "json_text",
    "objective_text",
    "print_table",
    "stderr_is_terminal",
    "stdout_is_terminal",
]


def stdout_is_terminal():
    return sys.stdout.isatty()


def stderr_is_terminal():
    return sys.stderr.isatty()


def fmt(x, digits=1):
    """``x`` with ``digits`` decimals, never ``-0.0``."""
    return f"{round(float(x), digits) + 0.0:.{digits}f}"


def frame_cells(label, frame):
    """A table row: ``label``, x y z (mm) and a b c (deg) of ``frame`` (4, 4, m), 3 decimals."""
    from ..job import frame_dict

    d = frame_dict(frame)
    return [label, *(fmt(v, 3) for v in d["xyz"]), *(fmt(v, 3) for v in d["abc"])]


def _json_default(obj):
    import numpy as np

    if isinstance(obj, np.ndarray | np.generic):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _encode(value):
    """Compact strict JSON of one value; NaN and inf become null (the slow path, only when needed)."""
    import json  # here, not at import: a table on stdout needs no JSON (a cached import: ~0.1 us a call)

    try:
        return json.dumps(value, default=_json_default, allow_nan=False)
    except ValueError:
        from ..fileio import to_jsonable  # the slow path only (fileio imports shutil, tempfile)

        cleaned = to_jsonable(value)
        if cleaned is value:
            raise
        return json.dumps(cleaned, default=_json_default, allow_nan=False)


def _record_blocks(value):
    """The blocks of records of a document value written one item per line, or None.

    A list of mappings is one block; a lazy :class:`cellplace.documents.RecordBlocks`
    (anything with ``blocks()``) yields its blocks as they are built.
    """
    if hasattr(value, "blocks") and not isinstance(value, dict | list | str):
        return value.blocks() if len(value) else None
    if isinstance(value, list) and value and all(isinstance(x, dict) for x in value):
        return iter([value])
    return None


def iter_json(doc):
    """The JSON text of a document in pieces (see :func:`json_text`), block by block for
    lazily built records (:class:`cellplace.documents.RecordBlocks`)."""
    if not isinstance(doc, dict):
        yield _encode(doc)
        return
    yield "{\n"
    for n, (key, value) in enumerate(doc.items()):
        head = ("" if n == 0 else ",\n") + f"  {_encode(str(key))}: "
        blocks = _record_blocks(value)
        if blocks is None:
            yield head + (_encode(value) if not hasattr(value, "blocks") else "[]")
            continue
        yield head + "[\n"
        for m, block in enumerate(blocks):
            yield ("" if m == 0 else ",\n") + ",\n".join("    " + _encode(x) for x in block)
        yield "\n  ]"
    yield "\n}"


def json_text(doc):
    """The JSON text of a document: strict JSON (NaN and inf become null), fast for 10,000 poses.

    A mapping is written one key per line, and a list of mappings under a key one
    item per line (e.g. one pose per line), each item compact.
    """
    return "".join(iter_json(doc))


def emit_json(doc):
    """Print ``doc`` as one JSON document on stdout, written piece by piece (records block by block)."""
    for piece in iter_json(doc):
        click.echo(piece, nl=False)
    click.echo("")


def echo_written(paths, err=False):
    """``wrote PATH``, one line per written file."""
    for p in paths:
        click.echo(f"wrote {p}", err=err)


#: the narrowest (characters) a wrapping column of :func:`print_table` becomes before columns are dropped
WRAP_MIN_WIDTH = 20


def print_table(headers, rows, title=None, styles=None, justify=None, keys=(0,), drop=None, wrap=None):
    """Print a table: rich (with colour) on a terminal, aligned plain text otherwise.

    ``rows``: lists of strings; ``styles``: per row a rich style (or None), or per
    row a list of per-cell styles; ``justify``: per column ``"left"`` / ``"right"``.

    Nothing a user may have to type is cut: the ``keys`` columns (indices; the
    first column by default: names, pose labels) are never truncated or wrapped,
    only the ``wrap`` columns (default: the left-justified ones) wrap. When the
    table is still wider than the terminal, whole columns are dropped, in the order
    of ``drop`` (indices; default: from the right, keys never), and a line says
    which ones and how to see them. Plain text (a pipe, a file) is never cut.
    """
    justify = list(justify or ["left"] * len(headers))
    keys = set(keys or ())
    wrap = {i for i, j in enumerate(justify) if j == "left" and i not in keys} if wrap is None else set(wrap)
    if stdout_is_terminal():
        from rich import box
        from rich.console import Console
        from rich.table import Table

        console = Console()
        order = list(drop) if drop is not None else [i for i in reversed(range(len(headers))) if i not in keys]
        order = [i for i in order if i not in keys]
        kept = list(range(len(headers)))

        def full(i):
            return max([len(headers[i])] + [len(str(r[i])) for r in rows])

        def least(i):  # the narrowest a column may become
            if i in wrap and i not in keys:
                words = [len(w) for r in rows for w in str(r[i]).split()] + [len(w) for w in headers[i].split()]
                return min(full(i), max(max(words, default=1), WRAP_MIN_WIDTH))
            return full(i)

        def needed(columns):  # SIMPLE_HEAVY without edge padding: a space either side of every separator
            return sum(least(i) for i in columns) + 3 * (len(columns) - 1) + 2

        def build(columns):
            table = Table(title=title, header_style="bold", title_justify="left", box=box.SIMPLE_HEAVY, pad_edge=False)
            for i in columns:
                if i in wrap and i not in keys:
                    table.add_column(headers[i], justify=justify[i], overflow="fold", min_width=least(i))
                else:
                    table.add_column(headers[i], justify=justify[i], no_wrap=True, min_width=full(i))
            for n, row in enumerate(rows):
                style = styles[n] if styles else None
                if isinstance(style, list):
                    cells = [f"[{style[i]}]{_escape(row[i])}[/]" if style[i] else _escape(row[i]) for i in columns]
                    table.add_row(*cells)
                else:
                    table.add_row(*(_escape(row[i]) for i in columns), style=style)
            return table

        dropped = []
        while order and needed(kept) > console.width:
            i = order.pop(0)
            kept.remove(i)
            dropped.append(i)
        table = build(kept)
        console.print(table)
        if dropped:
            names = ", ".join(f"'{headers[i]}'" for i in sorted(dropped))
            click.echo(
                f"(not shown at {console.width} columns: {names}; a wider terminal or --json shows every column)"
            )
        return
    widths = [max([len(h)] + [len(r[i]) for r in rows]) for i, h in enumerate(headers)]

    def fmt_row(cells):
        out = [c.rjust(w) if j == "right" else c.ljust(w) for c, w, j in zip(cells, widths, justify)]
        return "  ".join(out).rstrip()

    if title:
        click.echo(title)
    click.echo(fmt_row(headers))
    click.echo(fmt_row(["-" * w for w in widths]))
    for row in rows:
        click.echo(fmt_row(row))


def _escape(text):
    from rich.markup import escape

    return escape(str(text))


#: the terminal text of each objective's value (the record of cellplace.documents.objective_value)
OBJECTIVE_TEXT = {
    "nearest": "{:.1f} mm to C0",
    "robust": "+-{:.3f} mm uniform placement tolerance held",
    "margin": "{:.2f} deg margin",
    "manipulability": "{:.4f} min Yoshikawa manipulability",
    "feasibility": "{:.4g} mm^2 sum v^2",
}


def objective_text(record):
    """``"12.3 mm to C0"`` etc.: the short text of an objective record ``{name, value, unit, ...}``."""
    if record["value"] is None:
        return "none (no pose in reach)"
    return OBJECTIVE_TEXT[record["name"]].format(record["value"])


class Progress:
    """The ``progress(phase, iteration, value)`` callback of the optimiser: a rich status line
    on stderr when ``enabled`` (stderr is a terminal), nothing otherwise."""

    def __init__(self, enabled):
        self.enabled = enabled
        self.status = None

    def __enter__(self):
        if self.enabled:
            from rich.console import Console

            self.status = Console(stderr=True).status("optimising ...")
            self.status.__enter__()
        return self

    def __call__(self, phase, iteration, value):
        if self.status is not None:
            self.status.update(f"optimising: {phase}, iteration {iteration}, objective {value:.6g}")

    def __exit__(self, *exc):
        if self.status is not None:
            self.status.__exit__(*exc)
        return False

    @property
    def callback(self):
        return self if self.enabled else None
