"""The test harness itself: a missing hard dependency fails under CI=true (skips locally), and
two live processes never share a DDS domain id."""
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from ros_domain import claim_domain_id

HERE = Path(__file__).resolve().parent
MISSING = "corneal_cut_sim_no_such_module"


def _pytest_on(tmp_path, body, ci):
    """Run pytest on a two-file suite, one file using deps.require as ``body``, with CI set to
    ``ci`` (None: unset): (exit code, output)."""
    (tmp_path / "test_probe.py").write_text(textwrap.dedent(body))
    (tmp_path / "test_other.py").write_text("def test_other():\n    assert True\n")
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    if ci is not None:
        env["CI"] = ci
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), env.get("PYTHONPATH", "")])
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider",
                        "--rootdir", str(tmp_path), str(tmp_path)], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=120)
    return r.returncode, r.stdout + r.stderr


MODULE_LEVEL = f"""
from deps import require
require("{MISSING}")

def test_never_collected():
    pass
"""
IN_TEST = f"""
from deps import require

def test_needs_it():
    require("{MISSING}")

def test_present():
    assert require("json").dumps(1) == "1"
"""


@pytest.mark.parametrize("body", [MODULE_LEVEL, IN_TEST], ids=["module_level", "in_test"])
def test_missing_hard_dependency_fails_in_ci_and_skips_locally(tmp_path, body):
    rc, out = _pytest_on(tmp_path, body, ci="true")
    assert rc != 0 and "hard dependency" in out and MISSING in out, out[-2000:]
    assert " skipped" not in out, out[-2000:]
    for local in (None, "false"):
        rc, out = _pytest_on(tmp_path, body, ci=local)
        assert rc == 0 and "skipped" in out and MISSING in out, out[-2000:]
        assert "failed" not in out and "error" not in out.lower(), out[-2000:]


def test_domain_ids_held_at_once_are_distinct(tmp_path):
    held = [claim_domain_id(tmp_path) for _ in range(5)]
    ids = [d for d, _ in held]
    assert len(set(ids)) == 5
    # another process sees them all held and gets a sixth
    code = ("import sys; sys.path.insert(0, sys.argv[1]); from ros_domain import claim_domain_id;"
            " print(claim_domain_id(sys.argv[2])[0])")
    other = int(subprocess.run([sys.executable, "-c", code, str(HERE), str(tmp_path)],
                               capture_output=True, text=True, check=True, timeout=60).stdout)
    assert other not in ids
    # released (file closed, or the process ended): the id is free again
    held[2][1].close()
    again, f = claim_domain_id(tmp_path)
    assert again == ids[2]
    f.close()
    with pytest.raises(RuntimeError, match="every DDS domain id"):
        claim_domain_id(tmp_path, ids=tuple(ids[:2]))
    for _, lock in held:
        lock.close()


def test_this_process_holds_its_domain_id():
    """conftest claimed ROS_DOMAIN_ID for this process: nobody else can claim it now."""
    import conftest
    d = int(os.environ["ROS_DOMAIN_ID"])
    assert d == conftest._DOMAIN_ID
    got, f = claim_domain_id(ids=(d,) + tuple(i for i in range(1, 233) if i != d))
    try:
        assert got != d
    finally:
        f.close()
