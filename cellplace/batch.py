"""Many jobs, one verdict: ``cellplace check|optimize JOB|DIR ...`` on a process pool.

* :func:`expand_jobs`: the job files named by the arguments. A file is taken as
  given; a folder is searched recursively for ``*.yaml`` / ``*.yml`` in sorted
  order, skipping hidden folders (``.git``, ``.venv``) and the ``result.yaml`` of an
  ``optimize --out`` folder (a ``result.yaml`` beside a ``poses.csv``): it is an
  output, checked on purpose by naming it. Every other YAML file in a folder is a
  job, so keep robot files out of the folders given to ``check``.
* :func:`check_job` / :func:`optimize_job_file`: one job, run in a worker process;
  each returns an :class:`Outcome` (picklable, plain types) and never raises for
  bad input: the one-line error is part of the outcome.
* :func:`run_batch`: the jobs on a :class:`~concurrent.futures.ProcessPoolExecutor`
  (``jobs`` workers; ``jobs=1`` runs in this process), outcomes in input order.
* :func:`worst_code`: the exit code of a batch, the worst of its jobs (2 > 1 > 0;
  3 for an internal error of a job, above them all).
* :func:`junit_xml` / :func:`write_junit` (one test case per job) and
  :func:`annotations` (GitHub ``::error file=...,line=...::...`` lines).
* :class:`BatchProgress`: progress on stderr (rich on a terminal, a log line every
  few seconds otherwise).

Only the standard library at module level: the workers import the core.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = [
    "EXIT_INTERNAL",
    "BatchProgress",
    "LogProgress",
    "Outcome",
    "annotations",
    "check_job",
    "default_jobs",
    "workers_for",
    "expand_jobs",
    "is_folder",
    "single_threaded",
    "junit_xml",
    "load_outcome",
    "optimize_job_file",
    "out_subfolders",
    "run_batch",
    "worst_code",
    "write_junit",
]

#: a job failed with an unexpected exception (a bug in cellplace, not in the job)
EXIT_INTERNAL = 3
#: failing poses kept per job (the JUnit failure text lists them)
MAX_LISTED = 20
#: failing poses named in the one-line message of a JUnit failure / an annotation
MAX_MESSAGE = 5
YAML_SUFFIXES = (".yaml", ".yml")


#: with the default ``--jobs``, ``check`` gives each worker process at least this many jobs: a
#: check takes 5 to 100 ms, starting a worker 0.1 to 0.5 s, so a few jobs run faster in-process
CHECKS_PER_WORKER = 4


def workers_for(n_tasks, jobs=None, tasks_per_worker=1):
    """The worker processes for ``n_tasks``: ``jobs`` if given (``--jobs N``), else the
    cores (:func:`default_jobs`) but at most one per ``tasks_per_worker`` tasks; at least 1."""
    if jobs is not None:
        return max(1, int(jobs))
    return max(1, min(default_jobs(), n_tasks // max(1, tasks_per_worker)))


def default_jobs():
    """The cores this process may use (the most workers the default ``--jobs`` starts)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _is_optimize_output(path):
    return path.name == "result.yaml" and (path.parent / "poses.csv").exists()


def is_folder(arg):
    """Whether a command-line argument names a folder (``""`` is not ``.``; an impossible path is no folder)."""
    if not str(arg).strip():
        return False
    try:
        return Path(arg).is_dir()
    except (OSError, ValueError):  # e.g. a name too long, a NUL byte: the job's load reports it
        return False


def expand_jobs(arguments):
    """The job files (list of Path, input order, no duplicates) of files and folders.

    A missing argument is kept (its job then reports the one-line error).
    """
    out, seen = [], set()

    def add(p):
        key = os.path.normpath(str(p))
        if key not in seen:
            seen.add(key)
            out.append(p)

    for arg in arguments:
        path = Path(arg)
        if not is_folder(arg):
            add(path)
            continue
        found = []
        for root, dirs, files in os.walk(path):
            dirs[:] = sorted(d for d in dirs if not d.startswith("."))
            for name in files:
                p = Path(root) / name
                if p.suffix.lower() in YAML_SUFFIXES and not _is_optimize_output(p):
                    found.append(p)
        for p in sorted(found, key=lambda p: p.parts):
            add(p)
    return out


@dataclass
class Outcome:
    """What one job of a batch gave (plain, picklable types; mm and deg)."""

    file: str
    code: int = 0
    feasible: bool = False
    n_poses: int = 0
    n_failing: int = 0
    failing: list = field(default_factory=list)  # "(k,l): reason; reason" of the first MAX_LISTED
    worst_margin_deg: float | None = None
    seconds: float = 0.0
    summary: str = ""  # the one-line summary of the check
    error: str | None = None  # the one-line error (without "Error: ")
    error_file: str | None = None
    error_line: int | None = None
    frame_line: int | None = None  # the line of 'frame:' in the job file
    document: dict | None = None  # the --json document of the job
    written: list = field(default_factory=list)

    @property
    def status(self):
        return {0: "feasible", 1: "infeasible", 2: "bad input"}.get(self.code, "internal error")


def _failing(result):
    import numpy as np

    bad = np.flatnonzero(~result.feasible)
    items = []
    for i in bad[:MAX_LISTED]:
        why = [r for r in result.reasons[i] if not r.startswith(("singular", "near singular"))]
        items.append(f"{result.label(i)}: {'; '.join(why)}")
    return int(bad.size), items


def outcome_from_check(path, result, seconds=0.0, feasible=None, document=None):
    """The :class:`Outcome` of a :class:`~cellplace.check.CheckResult` (also for the one-job path)."""
    from .units import rad_to_deg

    feasible = result.all_feasible if feasible is None else feasible
    n_failing, failing = _failing(result)
    lines = getattr(result.job.data, "lines", {}) or {}
    return Outcome(
        file=str(path),
        code=0 if feasible else 1,
        feasible=bool(feasible),
        n_poses=result.n,
        n_failing=n_failing,
        failing=failing,
        worst_margin_deg=float(rad_to_deg(result.margin_min.min())) if result.n else None,
        seconds=seconds,
        summary=result.summary(),
        frame_line=lines.get("frame"),
        document=document,
    )


def _cap(text, limit=400):
    """One line of at most ``limit`` characters (as the CLI boundary's ``cap``; a 5,000-character path stays short)."""
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 1] + "\u2026"


def outcome_from_error(path, err, seconds=0.0):
    """The :class:`Outcome` of a job that raised ``err`` (an InputError: code 2; anything else: 3)."""
    from .errors import InputError

    if isinstance(err, InputError):
        return Outcome(
            file=str(path),
            code=2,
            seconds=seconds,
            error=_cap(str(err)),
            error_file=err.file,
            error_line=err.line,
        )
    import traceback  # only for a crashed job (not at import: check JOB imports this module)

    last = traceback.extract_tb(err.__traceback__)[-1:] if err.__traceback__ else []
    where = f" at {Path(last[0].filename).name}:{last[0].lineno}" if last else ""
    return Outcome(
        file=str(path),
        code=EXIT_INTERNAL,
        seconds=seconds,
        error=_cap(f"{path}: (internal): {type(err).__name__}: {err}{where} (a bug in cellplace, please report it)"),
        error_file=str(path),
    )


def check_job(path, frame=None, config=None, want_document=False):
    """Check one job file -> :class:`Outcome` (never raises for bad input)."""
    t0 = time.perf_counter()
    try:
        from .check import check
        from .job import load_job

        job = load_job(path)
        result = check(job, box2world=frame, configuration=config)
        document = None
        if want_document:
            from .documents import check_document

            document = check_document(result)
        return outcome_from_check(path, result, time.perf_counter() - t0, document=document)
    except Exception as err:  # noqa: BLE001 - the job's outcome says what happened
        return outcome_from_error(path, err, time.perf_counter() - t0)


def out_subfolders(paths, out_dir):
    """One output folder per job under ``out_dir``: the job's path relative to the jobs'
    common folder, without its suffix (``cells/a/job.yaml`` -> ``OUT/a/job``); unique."""
    resolved = [Path(os.path.abspath(p)) for p in paths]
    parents = [str(p.parent) for p in resolved]
    common = Path(os.path.commonpath(parents)) if parents else Path(".")
    return [Path(out_dir) / p.relative_to(common).with_suffix("") for p in resolved]


def load_outcome(path):
    """``(job, None)`` or ``(None, Outcome)`` for a job file that does not load (bad input)."""
    t0 = time.perf_counter()
    try:
        from .job import load_job

        return load_job(path), None
    except Exception as err:  # noqa: BLE001
        return None, outcome_from_error(path, err, time.perf_counter() - t0)


def optimize_job_file(path, out_dir=None, config=None, solver=None, objective=None, plots=True, want_document=False):
    """Optimise one job file (and write ``out_dir`` if given) -> :class:`Outcome`."""
    t0 = time.perf_counter()
    try:
        from . import report
        from .check import check, verify
        from .job import load_job
        from .optimize import optimize_all_configurations, optimize_job

        job = load_job(path)
        results = None
        if config == "auto":
            result, results = optimize_all_configurations(job, solver=solver, objective=objective)
        else:
            result = optimize_job(job, configuration=config, solver=solver, objective=objective)
        s = result.configuration
        before = check(job, box2world=job.box2world, configuration=s)
        after = check(job, box2world=result.frame, configuration=s)
        verified = verify(job, after)
        checks = None
        if results is not None:
            checks = [
                after if r is result else check(job, box2world=r.frame, configuration=r.configuration) for r in results
            ]
        written = []
        if out_dir is not None:
            Path(out_dir).mkdir(parents=True, exist_ok=True)
            written = report.write_optimize_outputs(
                out_dir, job, result, before, after, configurations=results, checks=checks, plots=plots
            )
        document = None
        if want_document:
            from .documents import optimize_document

            document = optimize_document(job, result, after, configurations=results, checks=checks)
            document["feasible"] = verified
            if out_dir is not None:
                document["files"] = [str(p) for p in written]
        outcome = outcome_from_check(path, after, time.perf_counter() - t0, feasible=verified, document=document)
        outcome.written = [str(p) for p in written]
        return outcome
    except Exception as err:  # noqa: BLE001
        return outcome_from_error(path, err, time.perf_counter() - t0)


#: whether this process may fork workers: numpy (and its BLAS threads) was first imported
#: after :func:`single_threaded` set one thread, or not at all
_FORK_SAFE = None


def single_threaded():
    """One BLAS thread per process (each worker is one process on one core), before numpy is
    imported if possible: then the pool may fork this process (cheap, the core already loaded)."""
    global _FORK_SAFE
    if _FORK_SAFE is None:
        _FORK_SAFE = "numpy" not in sys.modules
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(name, "1")
    os.environ.setdefault("MPLBACKEND", "Agg")


def run_batch(function, tasks, jobs=None, progress=None, preload=("cellplace.check", "cellplace.job")):
    """``function(*args, **kwargs)`` for each ``(label, args, kwargs)`` of ``tasks`` -> outcomes in order.

    ``jobs`` workers (default :func:`default_jobs`); with one worker or one task
    everything runs in this process. ``progress`` (a :class:`BatchProgress`) hears
    of each start and end; ``preload`` the modules imported before the workers fork.
    """
    jobs = default_jobs() if jobs is None else max(1, int(jobs))
    outcomes = [None] * len(tasks)
    if jobs == 1 or len(tasks) <= 1:
        for i, (label, args, kwargs) in enumerate(tasks):
            if progress:
                progress.started(label)
            outcomes[i] = function(*args, **kwargs)
            if progress:
                progress.finished(outcomes[i])
        return outcomes
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    single_threaded()
    if sys.platform == "win32":
        context = multiprocessing.get_context("spawn")
    elif _FORK_SAFE:  # the CLI: numpy loaded with one thread (or not yet), so fork is safe
        context = multiprocessing.get_context("fork")
        # import the core once here (single-threaded BLAS, see above): the workers inherit it
        import importlib

        for name in preload:
            importlib.import_module(name)
    else:  # e.g. inside a test process with BLAS threads: fork from a clean server instead
        context = multiprocessing.get_context("forkserver")
    with ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=context) as pool:
        pending = {}
        queue = list(enumerate(tasks))
        queue.reverse()

        def submit():
            i, (label, args, kwargs) = queue.pop()
            try:
                pending[pool.submit(function, *args, **kwargs)] = i
            except BrokenProcessPool as err:  # a worker died: the rest cannot run
                outcomes[i] = outcome_from_error(label, err)
                return
            if progress:
                progress.started(label)

        # a bounded queue: at most 8 tasks per worker in flight (thousands of jobs, little memory; enough
        # queued that a worker never waits for this process to hand it the next job)
        while queue and len(pending) < 8 * jobs:
            submit()
        while pending:
            done, _ = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
            if progress:
                progress.tick()
            for fut in done:
                i = pending.pop(fut)
                try:
                    outcomes[i] = fut.result()
                except Exception as err:  # noqa: BLE001 - e.g. a worker killed by the OOM killer
                    outcomes[i] = outcome_from_error(tasks[i][0], err)
                if progress:
                    progress.finished(outcomes[i])
                if queue:
                    submit()
    return outcomes


def worst_code(outcomes):
    """The exit code of a batch: internal error 3 > bad input 2 > infeasible 1 > 0."""
    return max((o.code for o in outcomes), default=0)


# --------------------------------------------------------------------------------------
# JUnit and GitHub annotations


def _message(o):
    if o.error:
        return o.error
    text = f"{o.n_failing}/{o.n_poses} poses infeasible"
    if o.failing:
        text += ": " + "; ".join(o.failing[:MAX_MESSAGE])
        if o.n_failing > MAX_MESSAGE:
            text += f"; and {o.n_failing - MAX_MESSAGE} more"
    return text


def junit_xml(outcomes, suite="cellplace check"):
    """The JUnit XML text: one ``<testsuite>``, one ``<testcase>`` per job (``classname``
    the job's folder, ``name`` its file name); an infeasible job has a ``<failure>``
    naming its failing poses, a bad file an ``<error>`` with the one-line message."""
    import xml.etree.ElementTree as ET

    failures = sum(1 for o in outcomes if o.code == 1)
    errors = sum(1 for o in outcomes if o.code >= 2)
    total = sum(o.seconds for o in outcomes)
    root = ET.Element("testsuites", name=suite, tests=str(len(outcomes)), failures=str(failures), errors=str(errors))
    ts = ET.SubElement(
        root,
        "testsuite",
        name=suite,
        tests=str(len(outcomes)),
        failures=str(failures),
        errors=str(errors),
        skipped="0",
        time=f"{total:.3f}",
    )
    for o in outcomes:
        p = Path(o.file)
        case = ET.SubElement(
            ts,
            "testcase",
            classname=str(p.parent).replace(os.sep, "/"),
            name=p.name,
            file=o.file,
            time=f"{o.seconds:.3f}",
        )
        if o.code == 1:
            el = ET.SubElement(case, "failure", message=_message(o), type="infeasible")
            el.text = "\n".join([o.summary, *o.failing])
        elif o.code >= 2:
            kind = "bad input" if o.code == 2 else "internal error"
            el = ET.SubElement(case, "error", message=_message(o), type=kind)
            el.text = o.error
        elif o.summary:
            out = ET.SubElement(case, "system-out")
            out.text = o.summary
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_junit(path, outcomes, suite="cellplace check"):
    """Write :func:`junit_xml` to ``path`` whole or not at all."""
    from .fileio import atomic_write

    atomic_write(path, junit_xml(outcomes, suite))


def _escape_property(text):
    return (
        str(text).replace("%", "%25").replace("\r", "%0D").replace("\n", "%0A").replace(":", "%3A").replace(",", "%2C")
    )


def _escape_data(text):
    return str(text).replace("%", "%25").replace("\r", "%0D").replace("\n", "%0A")


def annotations(outcomes):
    """GitHub Actions workflow commands, one ``::error ...`` line per failing job.

    A bad file points at the line of the loader's error (in the file it names, e.g. a
    robot file), an infeasible job at the ``frame:`` line of the job file.
    """
    lines = []
    for o in outcomes:
        if o.code == 0:
            continue
        if o.code >= 2:
            file, line, title = o.error_file or o.file, o.error_line, o.status
        else:
            file, line, title = o.file, o.frame_line, "infeasible"
        props = f"file={_escape_property(file)}"
        if line:
            props += f",line={int(line)}"
        props += f",title={_escape_property('cellplace: ' + title)}"
        lines.append(f"::error {props}::{_escape_data(_message(o))}")
    return lines


# --------------------------------------------------------------------------------------
# progress


class BatchProgress:
    """Progress of a batch on stderr: a rich bar on a terminal; otherwise one line every
    ``interval`` seconds (``job i of n, running FILE, elapsed``) that a CI log can hold;
    nothing when ``enabled`` is false (``--quiet``)."""

    def __init__(self, total, verb="check", enabled=True, terminal=None, interval=5.0, stream=None):
        self.total = total
        self.verb = verb
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.terminal = self.stream.isatty() if terminal is None else terminal
        self.interval = interval
        self.t0 = time.monotonic()
        self.last = self.t0
        self.done = 0
        self.running = []
        self._rich = None
        self._task = None

    def __enter__(self):
        if self.enabled and self.terminal:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self._rich = Progress(
                TextColumn(f"{self.verb}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                TextColumn("{task.description}"),
                console=Console(file=self.stream),
                transient=True,
            )
            self._rich.__enter__()
            self._task = self._rich.add_task("", total=self.total)
        return self

    def __exit__(self, *exc):
        if self._rich is not None:
            self._rich.__exit__(*exc)
        return False

    def started(self, label):
        self.running.append(str(label))
        self.tick()

    def finished(self, outcome):
        self.done += 1
        if outcome.file in self.running:
            self.running.remove(outcome.file)
        if self._rich is not None:
            self._rich.update(self._task, completed=self.done, description=self._running_text())
        self.tick()

    def _running_text(self):
        if not self.running:
            return ""
        more = f" (+{len(self.running) - 1})" if len(self.running) > 1 else ""
        return f"{self.running[0]}{more}"

    def tick(self):
        if not self.enabled or self._rich is not None:
            return
        now = time.monotonic()
        if now - self.last < self.interval:
            return
        self.last = now
        running = self._running_text()
        self.stream.write(
            f"cellplace {self.verb}: {self.done} of {self.total} jobs done, {now - self.t0:.0f} s elapsed"
            + (f", running {running}" if running else "")
            + "\n"
        )
        self.stream.flush()


class LogProgress:
    """The optimiser's ``progress(phase, iteration, value)`` callback for a log (stderr not a
    terminal): one line every ``interval`` seconds, so a short run prints nothing."""

    def __init__(self, label, interval=5.0, stream=None):
        self.label = label
        self.interval = interval
        self.stream = stream or sys.stderr
        self.t0 = self.last = time.monotonic()

    def __call__(self, phase, iteration, value):
        now = time.monotonic()
        if now - self.last < self.interval:
            return
        self.last = now
        self.stream.write(
            f"cellplace optimize: {self.label}: {phase}, iteration {iteration}, objective {value:.6g}, "
            f"{now - self.t0:.0f} s elapsed\n"
        )
        self.stream.flush()
