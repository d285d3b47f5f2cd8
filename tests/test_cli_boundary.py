"""The error boundary: exit 3 with a crash file for a bug, exit 4 for a stdout that cannot be
written, 141 for a reader that went away, capped error lines, the help for 'cellplace' alone."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import JOBS, ROOT

from cellplace.cli import cli
from cellplace.cli.boundary import (
    EXIT_ABORTED,
    EXIT_BAD_INPUT,
    EXIT_INTERNAL,
    EXIT_OUTPUT,
    MAX_ERROR_LINE,
    error_line,
)
from cellplace.errors import InputError

MAIN = "import sys; from cellplace.cli import main; sys.argv = ['cellplace'] + sys.argv[1:]; main()"


def per_pose(path, out):
    """A copy of the job at ``path`` with ``optimize: continuity: false`` (per-pose feasibility only)."""
    text = Path(path).read_text(encoding="utf-8")
    assert "continuity" not in text
    text, n = re.subn(r"\noptimize:[^\n]*\n", "\\g<0>  continuity: false\n", text, count=1)
    assert n == 1
    Path(out).write_text(text, encoding="utf-8")
    return Path(out)


def run_main(*args, code=MAIN, **kwargs):
    """The console script's function in a subprocess (real file descriptors, real exit code)."""
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], cwd=ROOT, **kwargs)


def boom(*args, **kwargs):
    raise RuntimeError("kaboom in the robots command")


# ---------------------------------------------------------------------------- internal errors


def test_unexpected_exception_exits_3_with_crash_file(runner, monkeypatch, tmp_path):
    monkeypatch.setenv("CELLPLACE_CRASH_DIR", str(tmp_path / "crashes"))
    monkeypatch.setattr(cli.commands["robots"], "callback", boom)
    result = runner.invoke(cli, ["robots"])
    assert result.exit_code == EXIT_INTERNAL == 3
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    line = lines[0]
    assert line.startswith("Error: internal error: RuntimeError: kaboom in the robots command (traceback written to ")
    path = line.split("traceback written to ", 1)[1].rstrip(")")
    files = list((tmp_path / "crashes").iterdir())
    assert [str(f) for f in files] == [path]
    assert files[0].name.startswith("cellplace-crash-") and files[0].name.endswith(f"-{os.getpid()}.txt")
    text = files[0].read_text(encoding="utf-8")
    assert "Traceback (most recent call last)" in text
    assert "in boom" in text and "RuntimeError: kaboom in the robots command" in text
    assert "command line: cellplace robots" in text
    assert "Traceback" not in result.stderr


def test_two_crashes_in_one_process_get_two_files(runner, monkeypatch, tmp_path):
    monkeypatch.setenv("CELLPLACE_CRASH_DIR", str(tmp_path))
    monkeypatch.setattr(cli.commands["robots"], "callback", boom)
    assert runner.invoke(cli, ["robots"]).exit_code == 3
    assert runner.invoke(cli, ["robots"]).exit_code == 3
    assert len(list(tmp_path.iterdir())) == 2


def test_crash_message_is_capped_but_the_path_is_not(runner, monkeypatch, tmp_path):
    monkeypatch.setenv("CELLPLACE_CRASH_DIR", str(tmp_path))

    def long_boom(*args, **kwargs):
        raise ValueError("x" * 200_000 + "\nsecond line")

    monkeypatch.setattr(cli.commands["robots"], "callback", long_boom)
    result = runner.invoke(cli, ["robots"])
    assert result.exit_code == 3
    (line,) = result.stderr.strip().splitlines()
    assert len(line) < 600 and "\u2026" in line
    path = line.split("traceback written to ", 1)[1].rstrip(")")
    assert os.path.isfile(path) and "x" * 1000 in open(path, encoding="utf-8").read()


def test_crash_file_unwritable_prints_the_traceback(runner, monkeypatch, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("CELLPLACE_CRASH_DIR", str(blocker / "crashes"))
    monkeypatch.setattr(cli.commands["robots"], "callback", boom)
    result = runner.invoke(cli, ["robots"])
    assert result.exit_code == 3
    first = result.stderr.splitlines()[0]
    assert first.startswith("Error: internal error: RuntimeError: kaboom") and "could not be written" in first
    assert "Traceback (most recent call last)" in result.stderr


def test_interrupt_is_not_infeasible(runner, monkeypatch):
    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli.commands["robots"], "callback", interrupt)
    result = runner.invoke(cli, ["robots"])
    assert result.exit_code == EXIT_ABORTED == 130


def test_crash_exit_code_of_the_console_script(tmp_path):
    """Outside CliRunner: the process really ends with 3 and the file is there."""
    code = (
        "import sys; from cellplace.cli import cli, main\n"
        "def boom(*a, **k): raise ZeroDivisionError('division by zero in a command')\n"
        "cli.commands['robots'].callback = boom\n"
        "sys.argv = ['cellplace', 'robots']; main()"
    )
    env = dict(os.environ, CELLPLACE_CRASH_DIR=str(tmp_path))
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, env=env)
    assert proc.returncode == 3, proc.stderr
    assert proc.stderr.startswith("Error: internal error: ZeroDivisionError: division by zero in a command")
    assert len(proc.stderr.strip().splitlines()) == 1
    (crash,) = tmp_path.iterdir()
    assert "ZeroDivisionError" in crash.read_text(encoding="utf-8")


# ---------------------------------------------------------------------------- stdout failures


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
@pytest.mark.parametrize(
    "args",
    [
        ["robots", "--json"],
        ["robots"],
        ["check", JOBS / "plate-96-kr6.yaml", "--json"],
        ["check", JOBS / "hex-19.yaml"],
    ],
)
def test_stdout_disk_full_is_exit_4_with_one_line(args):
    with open("/dev/full", "w") as full:
        proc = run_main(*args, stdout=full, stderr=subprocess.PIPE, text=True)
    assert proc.returncode == EXIT_OUTPUT == 4, proc.stderr
    assert proc.stderr == "Error: <stdout>: could not write output: No space left on device\n"


@pytest.mark.parametrize("args", [["robots"], ["robots", "--json"], ["check", JOBS / "hex-19.yaml"]])
def test_closed_stdout_is_exit_4_with_one_line(args):
    proc = run_main(
        *args,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        close_fds=True,
        preexec_fn=lambda: os.close(1),
    )
    assert proc.returncode == EXIT_OUTPUT, proc.stderr
    assert proc.stderr == "Error: <stdout>: could not write output: standard output is closed\n"


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_stdout_failure_keeps_the_csv_written_before(tmp_path):
    (tmp_path / "job").mkdir()
    job = per_pose(JOBS / "hex-19.yaml", tmp_path / "job" / "hex.yaml")  # feasible per pose
    out = tmp_path / "poses.csv"
    with open("/dev/full", "w") as full:
        proc = run_main("check", job, "--json", "--csv", out, stdout=full, stderr=subprocess.PIPE)
    assert proc.returncode == EXIT_OUTPUT
    reference = tmp_path / "ref" / "poses.csv"
    reference.parent.mkdir()
    ok = run_main("check", job, "--csv", reference, stdout=subprocess.DEVNULL)
    assert ok.returncode == 0
    assert out.read_bytes() == reference.read_bytes()  # whole, as without the failure
    assert sorted(p.name for p in tmp_path.iterdir()) == ["job", "poses.csv", "ref"]  # no temporary file left


# ---------------------------------------------------------------------------- help and capped lines


def test_no_command_prints_the_help_not_an_error_line(runner):
    result = runner.invoke(cli, [])
    assert result.exit_code == EXIT_BAD_INPUT
    assert result.stderr.startswith("Usage: cellplace")
    assert "Commands:" in result.stderr and "Exit codes:" in result.stderr and "internal error" in result.stderr
    assert not result.stderr.startswith("Error")
    assert len(result.stderr.splitlines()) > 10


def test_help_documents_exit_codes(runner):
    result = runner.invoke(cli, ["--help"])
    assert result.exit_code == 0
    text = " ".join(result.stdout.split())
    assert "3 internal error" in text and "4 stdout could not be written" in text


def test_error_line_caps_a_huge_value():
    err = InputError("job.yaml", "configuration", f"unknown configuration {'7' * 200_000!r}")
    line = error_line(err)
    assert len(line) == MAX_ERROR_LINE and line.endswith("\u2026")
    assert line.startswith("job.yaml: configuration: unknown configuration '777")


def test_huge_option_value_is_echoed_capped(runner):
    result = runner.invoke(cli, ["check", str(JOBS / "hex-19.yaml"), "--config", "x" * 200_000])
    assert result.exit_code == 2
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith("Error: cellplace check: --config: ")
    assert len(line) <= len("Error: ") + MAX_ERROR_LINE and line.endswith("\u2026")


# ---------------------------------------------------------------------------- output paths

SWEEP = ["sweep", "weiss-6r", "--from", "500 0 215 0 180 0", "--to", "1300 0 215 0 180 0", "--steps", "5"]


@pytest.mark.parametrize(
    "args, fragments",
    [
        (["check", JOBS / "hex-19.yaml", "--csv", ""], ["cellplace check: --csv: ", "empty"]),
        (["check", JOBS / "hex-19.yaml", "--csv", "  "], ["--csv: ", "empty"]),
        (["optimize", JOBS / "hex-19.yaml", "--out", ""], ["cellplace optimize: --out: ", "folder", "empty"]),
        ([*SWEEP, "--out", ""], ["cellplace sweep: --out: ", "empty"]),
        (["robot", "import", ROOT / "tests/data/gp8.urdf", "--out", ""], ["robot import: --out: ", "empty"]),
        (["robot", "import", "a\0b.urdf"], ["robot import: URDF|OPW-YAML: ", "NUL byte"]),
        (["check", JOBS / "hex-19.yaml", "--csv", "a\0b.csv"], ["check: --csv: ", "NUL byte"]),
        ([*SWEEP, "--out", "a\0b"], ["sweep: --out: ", "NUL byte"]),
    ],
)
def test_empty_output_paths_are_refused(runner, args, fragments):
    result = runner.invoke(cli, [str(a) for a in args])
    assert result.exit_code == 2, result.output
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith("Error: ") and all(f in line for f in fragments), line
    assert result.stdout == ""


def test_csv_at_a_folder_and_out_at_a_file_are_refused(runner, tmp_path):
    (tmp_path / "folder").mkdir()
    (tmp_path / "file").write_text("keep me")
    result = runner.invoke(cli, ["check", str(JOBS / "hex-19.yaml"), "--csv", str(tmp_path / "folder")])
    assert result.exit_code == 2 and "--csv: " in result.stderr and "is a directory" in result.stderr
    for args in (["optimize", str(JOBS / "hex-19.yaml")], SWEEP):
        result = runner.invoke(cli, [*map(str, args), "--out", str(tmp_path / "file")])
        assert result.exit_code == 2 and "--out: " in result.stderr and "is a file" in result.stderr
        assert result.stdout == ""
    assert (tmp_path / "file").read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "folder"]


def test_error_after_unflushed_output_keeps_its_code_and_one_line(monkeypatch, capsys):
    """Output still buffered when a command fails is flushed by the boundary (so that the
    interpreter's exit cannot fail on it and print its own traceback); a failing flush
    there keeps the command's exit code and its one error line."""

    class FullDisk:  # buffers writes; the flush finds the disk full
        def __init__(self):
            self.buffer, self.flushes = [], 0

        def write(self, text):
            self.buffer.append(text)
            return len(text)

        def flush(self):
            self.flushes += 1
            if self.buffer:
                raise OSError(28, "No space left on device")

        def isatty(self):
            return False

    def command(*args, **kwargs):
        sys.stdout.write("partial output")
        raise InputError("job.yaml", "box.counts", "expected two numbers")

    full = FullDisk()
    monkeypatch.setattr(cli.commands["robots"], "callback", command)
    monkeypatch.setattr(sys, "stdout", full)
    code = cli.main(args=["robots"], prog_name="cellplace", standalone_mode=False)
    assert code == EXIT_BAD_INPUT
    assert full.flushes >= 1 and sys.stdout is full
    assert capsys.readouterr().err == "Error: job.yaml: box.counts: expected two numbers\n"


def test_csv_that_is_the_job_file_is_refused(runner, tmp_path):
    job = per_pose(JOBS / "hex-19.yaml", tmp_path / "job.yaml")  # feasible per pose (C0 is not one motion)
    before = job.read_bytes()
    for csv_path in (job, tmp_path / "." / "job.yaml"):
        result = runner.invoke(cli, ["check", str(job), "--csv", str(csv_path)])
        assert result.exit_code == 2, result.output
        (line,) = result.stderr.strip().splitlines()
        assert line.startswith("Error: cellplace check: --csv: ") and "is the job file JOB" in line
    assert job.read_bytes() == before
    assert runner.invoke(cli, ["check", str(job), "--csv", str(tmp_path / "poses.csv")]).exit_code == 0
