"""Shared pytest setup: isolate ROS 2 discovery per test process."""

import builtins
import os
import sys

import pytest

from ros_domain import claim_domain_id

# A DDS domain no other live process on this machine holds (locked for this process's life;
# the nodes a test starts inherit it), localhost-only discovery, set before anything imports
# rclpy. NUMBA_NUM_THREADS is deliberately left untouched.
_DOMAIN_ID, _DOMAIN_LOCK = claim_domain_id()
os.environ['ROS_DOMAIN_ID'] = str(_DOMAIN_ID)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


#: modules collected first: under `make test` (two workers, whole modules, in collection order)
#: the first two go to the two workers at once. The twin experiments' two modules (each a module
#: fixture of FE runs, minutes long) are the longest, so they start at the beginning, one on
#: each worker, and the rest of the suite fills in after them.
FIRST_MODULES = ("test_discrepancy_twin.py", "test_discrepancy_twin_sensor.py")


def pytest_collection_modifyitems(config, items):
    """FIRST_MODULES' tests first, the rest in their order (a stable sort)."""
    items.sort(key=lambda item: item.path.name not in FIRST_MODULES)


@pytest.fixture
def tmp_out(tmp_path):
    """Per-test output folder."""
    return tmp_path


@pytest.fixture
def no_rerun(monkeypatch):
    """Make `import rerun` fail, as in a minimal ROS install."""
    real = builtins.__import__

    def fake(name, *a, **kw):
        if name == "rerun" or name.startswith("rerun."):
            raise ImportError("No module named 'rerun'")
        return real(name, *a, **kw)
    for mod in [m for m in sys.modules if m == "rerun" or m.startswith("rerun.")]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.setattr(builtins, "__import__", fake)
