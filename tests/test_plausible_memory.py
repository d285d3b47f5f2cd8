"""The pose limit's memory figure (cellplace/plausible.py ``BYTES_PER_POSE_OPTIMIZE``; docs/reliability.md
"The pose limit"): the measured growth of ``optimize``'s peak RSS per pose
(``MEASURED_BYTES_PER_POSE_OPTIMIZE``, benchmarks/bench_memory.py) times the stated safety factor
``MEMORY_SAFETY``, rounded up to 0.1 kB, and the message says that figure. No measurement here
(memory figures are the benchmark's)."""

import math

from test_reliability_inputs import job_text, refused

from cellplace import plausible
from cellplace.job import parse_job


def test_the_figure_is_the_measured_one_times_the_safety_factor():
    want = math.ceil(plausible.MEASURED_BYTES_PER_POSE_OPTIMIZE * plausible.MEMORY_SAFETY / 100) * 100
    assert plausible.BYTES_PER_POSE_OPTIMIZE == want
    assert plausible.MEMORY_SAFETY > 1.0
    assert plausible.BYTES_PER_POSE_OPTIMIZE >= plausible.MEASURED_BYTES_PER_POSE_OPTIMIZE * plausible.MEMORY_SAFETY
    want = math.ceil(plausible.MEASURED_BYTES_PER_POSE_CHECK * plausible.MEMORY_SAFETY / 100) * 100
    assert plausible.BYTES_PER_POSE_CHECK == want


def test_the_message_states_the_figure(monkeypatch):
    monkeypatch.setenv("CELLPLACE_MAX_POSES", "29")
    kb = f"{plausible.BYTES_PER_POSE_OPTIMIZE / 1000:g}"
    refused(parse_job, job_text(), match=rf"got 30 x 1 = 30; each pose needs about {kb} kB of memory in optimize")
