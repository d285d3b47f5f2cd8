"""Start-up as a CI step: check, robots, fk and ik import neither scipy nor matplotlib; optimize
imports matplotlib only when it draws. Each command runs in a fresh interpreter (sys.modules)."""

import os
import subprocess
import sys

import pytest
from conftest import JOBS, ROOT

PROBE = """
import sys
from cellplace.cli import main
try:
    main(sys.argv[1:])
except SystemExit:
    pass
print('HEAVY', sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'matplotlib'}), file=sys.stderr)
"""


def heavy_modules(*args):
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    r = subprocess.run(
        [sys.executable, "-c", PROBE, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300
    )
    line = [ln for ln in r.stderr.splitlines() if ln.startswith("HEAVY ")]
    assert line, r.stderr[-2000:]
    return eval(line[-1][6:])  # a list literal of module names


PAPER = str(JOBS / "paper-5x6.yaml")


@pytest.mark.parametrize(
    "args",
    [
        ["check", PAPER],
        ["check", PAPER, "--json"],
        ["check", str(JOBS), "--jobs", "1", "--junit", os.devnull],
        ["robots"],
        ["fk", "weiss-6r", "0", "0", "0", "0", "0", "0"],
        ["ik", "weiss-6r", "--frame", "500 0 215 0 180 0"],
    ],
    ids=["check", "check-json", "check-folder", "robots", "fk", "ik"],
)
def test_light_commands_import_no_scipy_or_matplotlib(args):
    assert heavy_modules(*args) == []


def test_optimize_imports_matplotlib_only_when_it_draws(tmp_path):
    assert heavy_modules("optimize", PAPER, "--out", str(tmp_path / "a"), "--no-plots") == ["scipy"]
    assert heavy_modules("optimize", PAPER) == ["scipy"]
    assert heavy_modules("optimize", PAPER, "--out", str(tmp_path / "b")) == ["matplotlib", "scipy"]


PROBE_MODULES = """
import sys
from cellplace.cli import main
try:
    main(sys.argv[2:])
except SystemExit:
    pass
print('LOADED', sorted(m for m in sys.argv[1].split(',') if m in sys.modules), file=sys.stderr)
"""


def loaded_modules(names, *args):
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    r = subprocess.run(
        [sys.executable, "-c", PROBE_MODULES, ",".join(names), *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    line = [ln for ln in r.stderr.splitlines() if ln.startswith("LOADED ")]
    assert line, r.stderr[-2000:]
    return eval(line[-1][7:])


# what 'check JOB' (one classic job, table on stdout) needs none of: the other commands, the cell
# model, the JSON documents and encoder, rich and shutil (no terminal), the file writers (no --csv),
# difflib (no unknown key)
NOT_FOR_CHECK = [
    "rich",
    "cellplace.cell",
    "cellplace.documents",
    "cellplace.fileio",
    "cellplace.cli.commands.optimize",
    "cellplace.cli.commands.study",
    "cellplace.cli.commands.sweep",
    "cellplace.optimize",
    "hashlib",
    "json",
    "difflib",
    "shutil",
]


def test_check_of_one_job_imports_only_what_it_uses():
    assert loaded_modules(NOT_FOR_CHECK, "check", PAPER) == []
    # a cell job does load the cell model; --json the documents
    cell = str(JOBS / "cell-3-stations.yaml")
    assert "cellplace.cell" in loaded_modules(["cellplace.cell"], "check", cell)
    assert loaded_modules(["cellplace.documents"], "check", PAPER, "--json") == ["cellplace.documents"]


def test_help_lists_every_command_without_numpy():
    # the commands are imported on first use; the help still lists (and so imports) them all
    from cellplace.cli import COMMANDS

    names = ["numpy", *(f"cellplace.cli.commands.{c}" for c in COMMANDS)]
    assert loaded_modules(names, "--help") == sorted(names[1:])


def test_the_cli_cell_test_is_the_cell_module_one():
    from cellplace.cell import is_cell_data as reference
    from cellplace.cli.commands.check import is_cell_data
    from cellplace.schema import load_yaml

    files = sorted(JOBS.glob("*.yaml"))
    datas = [load_yaml(f) for f in files]
    assert any(reference(d) for d in datas) and not all(reference(d) for d in datas)
    for d in [*datas, None, [], ["stations"], "stations", {"stations": None}, {"station": 1}, {}]:
        assert is_cell_data(d) == reference(d), d
