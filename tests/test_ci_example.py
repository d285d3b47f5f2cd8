"""The README's GitHub Actions workflow: its cellplace steps run in a temporary git repository
of a cell design with two jobs (one feasible, one not); exit codes and the JUnit files.

GitHub itself is not run: the test takes the ``run:`` steps of the workflow in the README
(between the ci-example markers), skips the install step (cellplace is installed here) and
runs them in order with bash, as the runner would (``if: failure()`` after a failed step).
"""

import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml
from conftest import JOBS, ROOT


def workflow():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"<!-- ci-example:start -->\n```yaml\n(.*?)```\n<!-- ci-example:end -->", text, re.S)
    assert block, "the README's CI example lost its markers"
    return yaml.safe_load(block.group(1))


def test_the_workflow_is_well_formed():
    wf = workflow()
    steps = wf["jobs"]["check"]["steps"]
    uses = [s["uses"].split("@")[0] for s in steps if "uses" in s]
    assert uses == [
        "actions/checkout",
        "actions/setup-python",
        "actions/upload-artifact",
        "mikepenz/action-junit-report",
    ]
    assert any("pip install" in s.get("run", "") for s in steps)
    upload = next(s for s in steps if s.get("uses", "").startswith("actions/upload-artifact"))
    assert upload["if"] == "always()" and upload["with"]["path"] == "reports/"


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git")
def test_the_workflow_steps_in_a_cell_repository(tmp_path):
    repo = tmp_path / "cell-design"
    (repo / "cells").mkdir(parents=True)
    # feasible per pose: hex-19's C0 is not one motion (joint 3 wraps), so this job says
    # continuity: false (the test is about the workflow's steps, not the motion)
    text = (JOBS / "hex-19.yaml").read_text(encoding="utf-8")
    assert "\noptimize:\n" in text and "continuity" not in text
    hex19 = text.replace("\noptimize:\n", "\noptimize:\n  continuity: false\n", 1)
    (repo / "cells" / "hex-19.yaml").write_text(hex19, encoding="utf-8")
    shutil.copy(JOBS / "paper-5x6.yaml", repo / "cells" / "paper-5x6.yaml")  # infeasible at C0
    env = dict(
        os.environ,
        PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
        OMP_NUM_THREADS="1",
        OPENBLAS_NUM_THREADS="1",
        MPLBACKEND="Agg",
        GIT_AUTHOR_NAME="t",
        GIT_AUTHOR_EMAIL="t@example.com",
        GIT_COMMITTER_NAME="t",
        GIT_COMMITTER_EMAIL="t@example.com",
    )
    for cmd in (["git", "init", "-q"], ["git", "add", "cells"], ["git", "commit", "-q", "-m", "two cells"]):
        subprocess.run(cmd, cwd=repo, env=env, check=True, capture_output=True)
    if shutil.which("cellplace", path=env["PATH"]) is None:
        pytest.skip("the cellplace console script is not installed next to this Python")

    failed, codes, outputs = False, [], []
    for step in workflow()["jobs"]["check"]["steps"]:
        if "run" not in step or "pip install" in step["run"]:
            continue
        condition = step.get("if", "success()")
        if (condition == "failure()" and not failed) or (condition == "success()" and failed):
            continue
        # GitHub runs a step with 'bash -e {0}' (stop at the first failing line)
        r = subprocess.run(
            ["bash", "-e", "-c", step["run"]], cwd=repo, env=env, capture_output=True, text=True, timeout=600
        )
        codes.append((step["name"], r.returncode))
        outputs.append(r.stdout + r.stderr)
        failed = failed or r.returncode != 0
    assert codes == [("Check every job", 1), ("Optimise the placements (for the artefacts)", 0)], outputs

    check_out = outputs[0]
    frame_line = 1 + next(
        i for i, ln in enumerate((JOBS / "paper-5x6.yaml").read_text().splitlines()) if ln.startswith("frame:")
    )
    assert (
        f"::error file=cells/paper-5x6.yaml,line={frame_line},title=cellplace%3A infeasible::30/30 poses infeasible"
        in check_out
    )
    assert "2 jobs (check): 1 feasible, 1 infeasible; exit code 1" in check_out

    suite = ET.parse(repo / "reports" / "check.xml").getroot().find("testsuite")
    assert (suite.get("tests"), suite.get("failures"), suite.get("errors")) == ("2", "1", "0")
    cases = {c.get("name"): c for c in suite.findall("testcase")}
    assert cases["hex-19.yaml"].find("failure") is None
    assert cases["paper-5x6.yaml"].find("failure").get("type") == "infeasible"

    opt = ET.parse(repo / "reports" / "optimize.xml").getroot().find("testsuite")
    assert (opt.get("tests"), opt.get("failures"), opt.get("errors")) == ("2", "0", "0")
    for name in ("hex-19", "paper-5x6"):
        result = repo / "reports" / "optimized" / name / "result.yaml"
        assert result.is_file() and not list(result.parent.glob("*.png"))
        again = subprocess.run(["cellplace", "check", str(result)], cwd=repo, env=env, capture_output=True)
        assert again.returncode == 0
