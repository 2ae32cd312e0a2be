"""The team of two threads that runs a whole advance call in one parallel region (fe.team):
its job word hands each item out once, from the front to the leader and from the back to the
helper; a cut through a plate gives the same bits as the phases in regions of their own, and
as a team whose helper never comes (the region's two iterations on one thread)."""
import numba
import numpy as np
import pytest
from numba import njit

from corneal_cut_sim.fe import solver as solver_module
from corneal_cut_sim.fe.kernels import CK_STEPS
from corneal_cut_sim.fe.stepper import advance, uses_team
from corneal_cut_sim.fe.team import DONE, claim, finish, new_team, post, wait_done
from test_edge_cutting import _insert_steps, _plate


@njit
def _claims(ctl):
    out = np.full(8, -9, np.int64)
    job = post(ctl, 1, 5)
    out[0] = claim(ctl, job, True)
    out[1] = claim(ctl, job, False)
    out[2] = claim(ctl, job, True)
    out[3] = claim(ctl, job, False)
    out[4] = claim(ctl, job, False)
    out[5] = claim(ctl, job, True)       # none left
    out[6] = claim(ctl, job - 1, True)   # a finished job's
    for _ in range(5):
        finish(ctl)
    wait_done(ctl, 5)
    nxt = post(ctl, 2, 1)
    out[7] = claim(ctl, job, False) + 10 * claim(ctl, nxt, False)
    return out


def test_the_job_word_hands_each_item_out_once():
    ctl = new_team()[0]
    out = _claims(ctl)
    assert list(out[:5]) == [0, 4, 1, 3, 2]
    assert out[5] == -1 and out[6] == -1
    assert out[7] == -1 + 10 * 0            # the old job has nothing; the new one item 0
    assert ctl[DONE] == 0                   # posting the new job cleared the count


def _cut(monkeypatch, threads, numba_threads):
    """Forces (N) of the blade through a plate, 0.3 mm in 5 ms samples, advance given
    `threads` while numba runs `numba_threads`; returns (solver, forces)."""
    s, _ = _plate(2e-4)
    monkeypatch.setattr(solver_module.ExplicitSolver, "_advance_call",
                        lambda self: lambda m, d, c, _t: advance(m, d, c, threads))
    numba.set_num_threads(numba_threads)
    try:
        f = list(_insert_steps(s, 0.3e-3))
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    return s, f


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs two numba threads")
def test_a_team_gives_the_bits_of_regions_per_phase(monkeypatch):
    team, f_team = _cut(monkeypatch, 2, 2)
    m, d = team.model.arrays, team.state
    assert uses_team(m, d, 2) and not uses_team(m, d, 1)
    regions, f_regions = _cut(monkeypatch, 1, 2)   # the per-phase parallel regions
    alone, f_alone = _cut(monkeypatch, 2, 1)       # a team whose helper comes after the end
    assert team.cpt_cut.any() and max(f_team) > 0.0 and team.clock[CK_STEPS] > 16
    assert f_team == f_regions == f_alone
    for other in (regions, alone):
        np.testing.assert_array_equal(team.x, other.x)
        np.testing.assert_array_equal(team.f_ext, other.f_ext)
        np.testing.assert_array_equal(team.body_impulse, other.body_impulse)
