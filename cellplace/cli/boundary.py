"""The one error boundary of the command line, and its exit codes.

:class:`CellplaceGroup` is the ``cellplace`` group's class. Its ``main`` turns
everything a command can end with into an exit code and at most one line on
stderr (capped at :data:`MAX_ERROR_LINE` characters):

* an :class:`~cellplace.errors.InputError` or a click usage error: one line
  ``Error: <file>: <key>: <what was expected>``, exit :data:`EXIT_BAD_INPUT` (2);
* a failed write to stdout (closed, disk full, I/O error): ``Error: <stdout>: could
  not write output: <reason>``, exit :data:`EXIT_OUTPUT` (4); the reader of a pipe
  going away (EPIPE, ``cellplace check ... | head``) is exit :data:`EXIT_BROKEN_PIPE`
  (141) without a message, as a shell reports it;
* any other exception (a bug): ``Error: internal error: <Type>: <message> (traceback
  written to <path>)``, exit :data:`EXIT_INTERNAL` (3); the full traceback goes to
  ``$CELLPLACE_CRASH_DIR`` or the system temp folder, ``cellplace-crash-<UTC
  time>-<pid>.txt``. So a crash can never pass for exit 1, "infeasible".

Commands therefore raise, they do not catch; they end with :data:`EXIT_OK` or
:data:`EXIT_INFEASIBLE` through ``ctx.exit(code)``. ``cellplace`` without a command
prints the group's help on stderr and exits 2, as click does.

Imports only click and the standard library (``cellplace --help`` stays fast).
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import sys
import warnings

import click

from ..errors import InputError, InputHint

__all__ = [
    "CRASH_DIR_ENV",
    "EXIT_ABORTED",
    "EXIT_BAD_INPUT",
    "EXIT_BROKEN_PIPE",
    "EXIT_INFEASIBLE",
    "EXIT_INTERNAL",
    "EXIT_OK",
    "EXIT_OUTPUT",
    "MAX_ERROR_LINE",
    "CellplaceGroup",
    "OutputError",
    "cap",
    "error_line",
    "write_crash_report",
]

#: success; for check and optimize: every pose feasible
EXIT_OK = 0
#: some pose infeasible (check), no verified feasible frame (optimize)
EXIT_INFEASIBLE = 1
#: bad input: a file, a key, an option or an argument (also a named output file that cannot be written)
EXIT_BAD_INPUT = 2
#: internal error: an unexpected exception (a bug); the traceback is written to a file
EXIT_INTERNAL = 3
#: the standard output could not be written (closed, disk full, I/O error)
EXIT_OUTPUT = 4
#: interrupted (Ctrl-C, click.Abort): 128 + SIGINT, as a shell reports it
EXIT_ABORTED = 130
#: the reader of stdout went away (``cellplace check ... | head``): 128 + SIGPIPE
EXIT_BROKEN_PIPE = 141

#: the longest error line (characters after ``Error: ``); longer ones end in an ellipsis
MAX_ERROR_LINE = 400
#: the longest exception message quoted in an internal-error line
MAX_CRASH_MESSAGE = 200
#: the environment variable naming the folder for crash reports (default: the system temp folder)
CRASH_DIR_ENV = "CELLPLACE_CRASH_DIR"


def cap(text, limit=MAX_ERROR_LINE):
    """``text`` on one line (whitespace runs -> one space), at most ``limit`` characters (ending ``…``)."""
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 1] + "\u2026"


def error_line(err):
    """The one-line message (without ``Error: ``) for an InputError or a click UsageError, capped."""
    if isinstance(err, InputError):
        text = str(err)
    else:
        ctx = getattr(err, "ctx", None)
        where = ctx.command_path if ctx is not None else "cellplace"
        key = "(usage)"
        param = getattr(err, "param", None)
        if isinstance(err, click.MissingParameter):
            message = err.format_message()
            if param is not None:
                key = _param_name(param)
        elif isinstance(err, click.BadParameter) and param is not None:
            key, message = _param_name(param), err.message
        else:
            message = err.format_message()
            key, message = _explain(err, ctx, key, message)
        text = f"{where}: {key}: {message} (see '{where} --help')"
    return cap(text)


def _explain(err, ctx, key, message):
    """Say what the user most likely meant for click's terse usage errors: ``(key, message)``."""
    if isinstance(err, click.NoSuchOption) and re.fullmatch(r"-[0-9.]+", err.option_name or ""):
        return key, (
            f"{message.rstrip('.')}: a negative number was read as an option; give the numbers of a frame as one "
            'quoted argument, e.g. --frame "350 -125 0 0 0 0"'
        )
    found = re.fullmatch(r"Argument '(\w+)' takes (\d+) values\.?", message)
    if found and ctx is not None:
        param = next((p for p in ctx.command.params if p.name == found.group(1)), None)
        if param is not None:
            shown = param.metavar or param.human_readable_name
            return shown, f"expected {found.group(2)} values ({shown}), got fewer"
    return key, message


def _param_name(param):
    if isinstance(param, click.Argument):
        return param.human_readable_name
    return max(param.opts, key=len) if param.opts else str(param.name)


class OutputError(Exception):
    """A write to stdout failed (raised by the guard around ``sys.stdout`` instead of the OSError)."""

    def __init__(self, err):
        self.errno = getattr(err, "errno", None)
        self.reason = getattr(err, "strerror", None) or str(err) or type(err).__name__
        super().__init__(self.reason)


class _GuardedStdout:
    """``sys.stdout`` while a command runs: an OSError on write or flush becomes an
    :class:`OutputError`; a closed stdout (``sys.stdout is None``, e.g. ``>&-``) fails on
    the first write instead of a command's ``None.isatty()`` crashing."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text):
        if isinstance(text, bytes | bytearray):  # as a text stream: click probes with b""
            raise TypeError("write() argument must be str, not bytes")
        if self._stream is None:
            if not text:
                return 0
            raise OutputError(OSError(errno.EBADF, "standard output is closed"))
        try:
            return self._stream.write(text)
        except OSError as err:
            raise OutputError(err) from None

    def flush(self):
        if self._stream is None:
            return
        try:
            self._stream.flush()
        except OSError as err:
            raise OutputError(err) from None

    def isatty(self):
        try:
            return self._stream is not None and self._stream.isatty()
        except (OSError, ValueError):
            return False

    @property
    def encoding(self):
        return getattr(self._stream, "encoding", None) or "utf-8"

    @property
    def errors(self):
        return getattr(self._stream, "errors", None) or "strict"

    def writable(self):
        return True

    def __getattr__(self, name):
        if self._stream is None:
            raise AttributeError(name)
        return getattr(self._stream, name)


def _silence_stdout(stream):
    """After a failed write: point fd 1 at the null device so that the interpreter's final
    flush of what is still buffered does not fail again (and print its own traceback)."""
    with contextlib.suppress(Exception):  # no file descriptor (CliRunner), or none to replace
        fd = stream.fileno()
        null = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(null, fd)
        finally:
            os.close(null)


def write_crash_report(err, argv=None):
    """Write the traceback of ``err`` to a new crash file; returns its path, or None if that failed."""
    import tempfile
    import time
    import traceback

    from .. import __version__

    folder = os.environ.get(CRASH_DIR_ENV) or tempfile.gettempdir()
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    text = (
        f"cellplace {__version__} internal error\n"
        f"time: {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}\n"
        f"python: {sys.version.split()[0]} ({sys.executable})\n"
        f"command line: {' '.join(['cellplace', *map(str, argv if argv is not None else sys.argv[1:])])}\n\n"
        + "".join(traceback.format_exception(type(err), err, err.__traceback__))
    )
    try:
        os.makedirs(folder, exist_ok=True)
        for n in range(100):
            path = os.path.join(folder, f"cellplace-crash-{stamp}-{os.getpid()}{f'-{n}' if n else ''}.txt")
            try:
                with open(path, "x", encoding="utf-8") as fh:
                    fh.write(text)
            except FileExistsError:
                continue
            return path
    except OSError:
        return None
    return None


def _internal_error(err, argv):
    path = write_crash_report(err, argv)
    message = cap(str(err) or "(no message)", MAX_CRASH_MESSAGE)
    where = f"traceback written to {path}" if path else "the traceback could not be written to a file"
    line = f"internal error: {type(err).__name__}: {message} ({where})"
    click.echo(f"Error: {cap(line, MAX_ERROR_LINE + 300)}", err=True)  # never cut the crash file's path
    if path is None:
        import traceback

        traceback.print_exception(type(err), err, err.__traceback__, file=sys.stderr)


def _show_hint(show):
    """``warnings.showwarning`` that prints an :class:`InputHint` as ``hint: <file>:<line>: <key>: <text>``
    (yellow, on stderr: ``--json`` output stays JSON) and hands other warnings to ``show``."""

    def showwarning(message, category, filename, lineno, file=None, line=None):
        if isinstance(category, type) and issubclass(category, InputHint):
            click.secho(f"hint: {cap(message, 2 * MAX_ERROR_LINE)}", fg="yellow", err=True)
        else:
            show(message, category, filename, lineno, file, line)

    return showwarning


class CellplaceGroup(click.Group):
    """A click group whose ``main`` is the error boundary of every subcommand (see the module).

    Commands end with a non-zero exit code through ``ctx.exit(code)``; a command's
    integer return value is also taken as its exit code (click cannot tell the two
    apart), so return None.
    """

    def invoke(self, ctx):
        """Run the subcommand; a usage error click raises without a context gets the subcommand's."""
        given = [*(ctx._protected_args if hasattr(ctx, "_protected_args") else ctx.protected_args), *ctx.args]
        try:
            return super().invoke(ctx)
        except click.UsageError as err:
            if (err.ctx is None or err.ctx.command is self) and given:
                cmd = self.get_command(ctx, given[0])
                if cmd is not None:
                    err.ctx = click.Context(cmd, info_name=given[0], parent=ctx)
            raise

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        stdout = sys.stdout
        sys.stdout = _GuardedStdout(stdout)
        try:
            with warnings.catch_warnings():  # a loader's InputHint: one 'hint:' line on stderr, each once
                warnings.simplefilter("default", InputHint)
                warnings.showwarning = _show_hint(warnings.showwarning)
                code = self._run(args, prog_name, complete_var, extra)
        finally:
            sys.stdout = stdout
        if standalone_mode:
            sys.exit(code)
        return code

    def _run(self, args, prog_name, complete_var, extra):
        try:
            rv = super().main(args=args, prog_name=prog_name, complete_var=complete_var, standalone_mode=False, **extra)
            code = rv if isinstance(rv, int) and not isinstance(rv, bool) else EXIT_OK
            sys.stdout.flush()  # a failure to write the last buffered output is reported here, not lost
        except click.exceptions.NoArgsIsHelpError as err:  # 'cellplace' alone: the help, as click prints it
            click.echo(err.ctx.get_help(), err=True)
            code = EXIT_BAD_INPUT
        except (InputError, click.UsageError) as err:
            click.echo(f"Error: {error_line(err)}", err=True)
            code = EXIT_BAD_INPUT
        except click.ClickException as err:  # e.g. FileError
            click.echo(f"Error: {cap(err.format_message())}", err=True)
            code = err.exit_code
        except click.Abort:
            click.echo("Aborted!", err=True)
            code = EXIT_ABORTED
        except OutputError as err:
            _silence_stdout(sys.stdout._stream if isinstance(sys.stdout, _GuardedStdout) else sys.stdout)
            if err.errno == errno.EPIPE:
                code = EXIT_BROKEN_PIPE  # the reader went away: nothing to say, as a shell
            else:
                click.echo(f"Error: <stdout>: could not write output: {cap(err.reason)}", err=True)
                code = EXIT_OUTPUT
        except SystemExit as err:
            # click ends with exit 1 when a write to stderr fails with EPIPE (e.g. '2>&1 | head');
            # 1 means "infeasible" here, so say 141 (128 + SIGPIPE) as a shell would
            from click.utils import PacifyFlushWrapper

            if not isinstance(sys.stdout, PacifyFlushWrapper):
                raise
            code = EXIT_BROKEN_PIPE
            del err
        except Exception as err:  # a bug: never let it pass for a verdict
            _internal_error(err, args)
            code = EXIT_INTERNAL
        if code not in (EXIT_OK, EXIT_OUTPUT, EXIT_BROKEN_PIPE):
            try:  # output written before the error: flush it now, so that the interpreter's exit cannot fail
                sys.stdout.flush()
            except OutputError:
                _silence_stdout(sys.stdout._stream if isinstance(sys.stdout, _GuardedStdout) else sys.stdout)
        return code
