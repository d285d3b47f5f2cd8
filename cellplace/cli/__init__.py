"""The command line: ``cellplace robots | fk | ik | check | sweep | optimize | robot import | schema``.

Layout (each command calls the library with the library's argument names; the
command modules only parse, call and present):

* :mod:`.boundary`: :class:`~.boundary.CellplaceGroup`, the one error boundary (an
  :class:`~cellplace.errors.InputError` or a usage error anywhere becomes one line
  ``Error: <file>: <key>: <what was expected>``, exit 2, no traceback) and the exit
  codes ``EXIT_OK``, ``EXIT_INFEASIBLE``, ``EXIT_BAD_INPUT``, ``EXIT_INTERNAL`` (an
  unexpected exception: traceback to a crash file), ``EXIT_OUTPUT`` (stdout could not be
  written), ``EXIT_BROKEN_PIPE``;
* :mod:`.options`: the option bundles as decorators (``frame_option``,
  ``config_option``, ``tool_option``, ``json_option``, ``out_option``, ...) and
  ``parse_frame`` / ``parse_configuration``;
* :mod:`.render`: ``print_table``, number formatting, ``emit_json``,
  ``echo_written``, the progress display;
* :mod:`.commands`: one module per command. The JSON documents come from
  :mod:`cellplace.documents`.

Adding a command (e.g. ``export``)
----------------------------------

1. Write ``cellplace/cli/commands/export.py`` defining ``command``, a
   :class:`click.Command` (or a :class:`click.Group` for ``robot import``-style
   subcommands) named as typed, plus ``__all__ = ["command"]``::

       import click

       from ..options import json_option
       from ..render import emit_json


       @click.command(name="export")
       @click.argument("job_file", metavar="JOB")
       @json_option
       def command(job_file, as_json):
           \"\"\"One line of help. ... Example: cellplace export jobs/paper-5x6.yaml\"\"\"
           from ...job import load_job  # the core only inside the function

           ...

2. Add its module name to :data:`COMMANDS` below (one line). A command module is
   imported when its command is first looked up (``cli.commands`` is a lazy mapping), so
   ``cellplace check JOB`` imports the check command alone; ``cellplace --help`` lists,
   and so imports, them all.

Raise :class:`~cellplace.errors.InputError` or ``click.BadParameter`` for bad input
(never catch them: the group prints the one line); end with
``click.get_current_context().exit(EXIT_INFEASIBLE)`` for "ran, but not feasible".
Import numpy, scipy, matplotlib, rich and the cellplace core only inside the
command function: ``cellplace --help`` imports click alone (a test checks it).
"""

from __future__ import annotations

import importlib
from collections.abc import MutableMapping

import click

from .. import __version__
from .boundary import CellplaceGroup

__all__ = ["COMMANDS", "CONTEXT", "cli", "main"]

#: the registry: one module per command under cellplace/cli/commands/, each defining ``command``
COMMANDS = [
    "robots",
    "fk",
    "ik",
    "check",
    "sweep",
    "optimize",
    "robot",
    "export",
    "schema",
    "study",
]

CONTEXT = {"help_option_names": ["-h", "--help"], "max_content_width": 100}


@click.group(name="cellplace", cls=CellplaceGroup, context_settings=CONTEXT)
@click.version_option(__version__, prog_name="cellplace")
def cli():
    """Place a box of workpieces so that a 6R robot reaches every grid pose.

    Files and screens use mm and degrees; grid indices (k, l) count from 0.

    \b
    Exit codes: 0 success / all feasible, 1 some pose infeasible, 2 bad input,
    3 internal error (a bug; the traceback is written to a file, its path printed),
    4 stdout could not be written, 141 the reader of stdout went away, 130 interrupted.

    \b
    Examples:
      cellplace robots
      cellplace check jobs/paper-5x6.yaml
      cellplace check jobs/paper-5x6.yaml --frame "350 -125 0 0 0 0" --json
      cellplace optimize jobs/paper-5x6.yaml --out out/paper
      cellplace sweep weiss-6r --from "500 0 215 0 180 0" --to "1300 0 215 0 180 0" --out out/fig3
    """


class _LazyCommands(MutableMapping):
    """``cli.commands``: the registry's names at once, each command module imported on first use.

    ``cellplace check JOB`` imports the check command alone (not optimize's, study's, ...);
    ``cellplace --help`` lists them all and so imports every command module (click alone,
    still no numpy). Commands added with ``cli.add_command`` are kept as given."""

    def __init__(self, names):
        self._names = list(names)
        self._loaded = {}

    def __getitem__(self, name):
        if name not in self._loaded:
            if name not in self._names:
                raise KeyError(name)
            self._loaded[name] = importlib.import_module(f"{__package__}.commands.{name}").command
        return self._loaded[name]

    def __setitem__(self, name, command):
        if name not in self._names:
            self._names.append(name)
        self._loaded[name] = command

    def __delitem__(self, name):
        self._names.remove(name)
        self._loaded.pop(name, None)

    def __iter__(self):
        return iter(list(self._names))

    def __len__(self):
        return len(self._names)

    def __contains__(self, name):
        return name in self._names


cli.commands = _LazyCommands(COMMANDS)


def main(argv=None):
    """Console-script entry point (``cellplace = cellplace.cli:main``)."""
    cli.main(args=argv, prog_name="cellplace")
