"""cellplace: where to put the box so that a 6R robot reaches every grid pose.

The Python API (mm and degrees, like the files; docs/python.md)::

    import cellplace as cp

    job = cp.load_job("jobs/paper-5x6.yaml")
    placement = cp.optimize_job(job)
    print(placement.frame, placement.feasible)

:func:`load_job`, :func:`make_job`, :func:`check_job`, :func:`optimize_job`,
:func:`export_job` and the records :class:`Frame`, :class:`PoseRow`, :class:`CheckReport`,
:class:`Placement` come from :mod:`cellplace.api`; they are loaded on first use, so
that ``import cellplace`` (and ``cellplace --help``) stays free of numpy and scipy.
The array core (transforms, kinematics, virtual robot, checks, optimisation, in m and
rad) is free of I/O; the command line lives in :mod:`cellplace.cli`.
"""

__all__ = ["__version__"]

__version__ = "0.1.0"

__all__ = [
    "CellPlacement",
    "CellReport",
    "CheckReport",
    "Frame",
    "InputError",
    "Placement",
    "PoseRow",
    "StationReport",
    "__version__",
    "check_job",
    "export_job",
    "load_cell",
    "load_job",
    "make_job",
    "optimize_job",
]

_API = frozenset(__all__) - {"__version__"}


def __getattr__(name):
    # loaded on first use (PEP 562); the names differ from the submodules (check, optimize,
    # export), which Python binds on the package when they are imported
    if name in _API:
        from . import api

        for public in _API:
            globals()[public] = getattr(api, public)
        return globals()[name]
    raise AttributeError(f"module 'cellplace' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | _API)
