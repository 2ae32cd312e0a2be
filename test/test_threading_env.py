"""The package's default for numba's OpenMP workers: a short spin, then sleep; a user's own
OMP_WAIT_POLICY or GOMP_SPINCOUNT is left alone."""
import json
import os
import subprocess
import sys

_SCRIPT = ("import json, os, corneal_cut_sim; print(json.dumps({k: os.environ.get(k) for k in "
           "('OMP_WAIT_POLICY', 'GOMP_SPINCOUNT')}))")


def _env_after_import(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    env.update(extra)
    out = subprocess.run([sys.executable, "-c", _SCRIPT], env=env, capture_output=True,
                         text=True, timeout=120, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_default_is_a_short_spin_then_sleep():
    assert _env_after_import() == {"OMP_WAIT_POLICY": "PASSIVE", "GOMP_SPINCOUNT": "3000"}


def test_a_users_own_setting_wins():
    assert _env_after_import(OMP_WAIT_POLICY="ACTIVE") == {"OMP_WAIT_POLICY": "ACTIVE",
                                                           "GOMP_SPINCOUNT": None}
    assert _env_after_import(GOMP_SPINCOUNT="0") == {"OMP_WAIT_POLICY": None,
                                                     "GOMP_SPINCOUNT": "0"}
