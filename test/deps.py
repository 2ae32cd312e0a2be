"""Test dependencies. A hard dependency (rclpy, rerun: install_requires and the ros extra) that
is missing skips its tests on a developer's machine but fails them in CI (CI=true in the
environment), so that a broken install cannot pass as a green run of skips. Optional ones
(launch_ros, not in the pip wheels) use pytest.importorskip directly."""
import os

import pytest


def in_ci():
    """True where the environment says CI (CI=true, 1 or yes, as CI services set it)."""
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


def require(name, minversion=None):
    """Import and return the hard dependency ``name`` (at least ``minversion`` if given); if it
    is missing: a skip locally, a failure under CI=true. Works at module level (the module's
    tests are skipped, or its collection fails) and inside a test."""
    try:
        return pytest.importorskip(name, minversion=minversion)
    except pytest.skip.Exception as exc:
        if not in_ci():
            raise
        why = str(exc)
    pytest.fail(f"hard dependency {name!r} is missing in CI (CI=true): {why}", pytrace=False)
