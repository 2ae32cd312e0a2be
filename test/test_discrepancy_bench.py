"""bench --discrepancy's bookkeeping, without FE runs: which effects it hides (the catalog's,
so a new entry slots in), the shared magnitude levels, the confusion matrix, the recovery and
false-discovery counts, and the report's wall times. The workflow itself is stood in for; its
verdicts on FE twins are test_discrepancy_twin's."""
import numpy as np
import pytest

from corneal_cut_sim.config import build_config
from corneal_cut_sim.discrepancy import bench
from corneal_cut_sim.discrepancy.catalog import NAMES, candidate
from corneal_cut_sim.discrepancy.twin import HIDDEN


def test_hidden_effects_are_the_catalog_names_the_twin_can_hide(monkeypatch):
    got = bench.trial_effects()
    assert got[-1] is None
    assert list(got[:-1]) == [n for n in NAMES if n in HIDDEN]
    assert "drift" not in got  # outside the catalog: a twin test, not a benchmark row
    monkeypatch.setattr(bench, "NAMES", NAMES + ("viscoelastic",))
    monkeypatch.setattr(bench, "HIDDEN", {**HIDDEN, "viscoelastic": ("x", 0.1, 0.3, "-")})
    assert bench.trial_effects()[-2:] == ("viscoelastic", None)


def test_magnitude_levels_span_the_twin_range():
    for name in bench.trial_effects()[:-1]:
        lv = bench.levels(name)
        assert len(lv) == bench.LEVELS
        assert lv[0] == HIDDEN[name][1] and lv[-1] == HIDDEN[name][2]


class _Fit:
    def __init__(self, values):
        self.values = values
        self.stderr = {p: 0.01 * abs(v) for p, v in values.items()}


def test_confusion_recovery_and_false_discoveries(monkeypatch):
    """A stand-in workflow that names the hidden effect at 1.1x its magnitude, except in the
    first friction trial (unexplained) and the first null trial (a false load_cell_lag):
    counted as such; the magnitudes come from the shared levels."""
    seen = []

    def twin(sim, iop, rng, hidden, magnitude=None):
        seen.append((hidden, magnitude))
        return [hidden, len([s for s in seen if s[0] == hidden]) - 1], None, magnitude

    def analyse(runs, cfg, sim=None):
        hidden, k = runs
        if hidden == "friction" and k == 0:
            return None, {"effect": "unexplained"}
        if hidden is None:
            return None, {"effect": "load_cell_lag" if k == 0 else "none"}
        p = candidate(hidden).param
        true = seen[-1][1]
        return None, {"effect": hidden, "best_fit": _Fit({p: 1.1 * true})}

    class Sim:
        runs = 0

        def __init__(self, cfg):
            pass

    monkeypatch.setattr(bench, "twin_runs", twin)
    monkeypatch.setattr(bench, "analyse", analyse)
    monkeypatch.setattr(bench, "Simulator", Sim)
    effects = ("load_cell_lag", "friction", None)
    rep = bench.run(build_config(), trials=3, effects=effects)
    for hidden, magnitude in seen:
        if hidden is not None:
            assert np.isclose(bench.levels(hidden), magnitude).any()
    assert rep["confusion"] == {"load_cell_lag": {"load_cell_lag": 3},
                                "friction": {"unexplained": 1, "friction": 2},
                                "none": {"load_cell_lag": 1, "none": 2}}
    assert rep["right"]["friction"] == pytest.approx(2 / 3)
    assert rep["recovery"] == {"load_cell_lag": 1.0, "friction": pytest.approx(2 / 3)}
    assert rep["false_discoveries"] == 1
    text = bench.format_report(rep)
    assert "named right overall: 7/9" in text and "false discoveries in the null trials: 1" in text
    assert "one workflow run:" in text and "at 20 trials per row" in text


def test_plan_groups_the_trials_of_one_magnitude():
    """Every seeded trial once, its magnitude the seeded pick of the levels; the trials of one
    (effect, magnitude) consecutive: a group shares its FE runs (in one worker)."""
    effects = ("load_cell_lag", "friction", None)
    plan = bench.trial_plan(7, seed=3, effects=effects)
    assert sorted((e, k) for e, k, _h, _m in plan) == [(e, k) for e in range(3) for k in range(7)]
    for e, k, hidden, magnitude in plan:
        assert hidden == effects[e]
        if hidden is None:
            assert magnitude is None
        else:
            rng = np.random.default_rng([3, k, e])
            assert magnitude == float(rng.choice(bench.levels(hidden)))
    groups = bench.groups_of(plan)
    keys = [(g[0][2], g[0][3]) for g in groups]
    assert len(keys) == len(set(keys))
    assert sum(len(g) for g in groups) == len(plan)
    assert all({(t[2], t[3]) for t in g} == {(g[0][2], g[0][3])} for g in groups)
    assert len([k for k in keys if k[0] is None]) == 1
    pieces = bench.groups_of(plan, most=2)
    assert all(len(g) <= 2 for g in pieces) and sum(len(g) for g in pieces) == len(plan)
    assert all(len({(t[2], t[3]) for t in g}) == 1 for g in pieces)
    tasks = bench.interleaved(pieces)
    assert sorted(map(tuple, map(tuple, tasks))) == sorted(map(tuple, map(tuple, pieces)))
    assert [g[0][2] for g in tasks[:3]] == [None, "friction", "load_cell_lag"]
