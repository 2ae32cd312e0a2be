"""Twin experiments with the effect in the tissue (test/twin_helpers.py): a speed law of the
toughness and a Prony term, each hidden in FE-made data; the workflow names it, recovers its
magnitude and closes the gap, and tells the two apart."""
import pytest

from twin_helpers import analysed, check_lag_and_rate_not_grouped, \
    check_named_recovered_and_closed, simulator

HIDDEN = ("toughness_rate", "viscoelastic")


@pytest.fixture(scope="module")
def cases():
    cfg, sim = simulator()
    return {hidden: analysed(sim, cfg, hidden) for hidden in HIDDEN}


@pytest.mark.parametrize("hidden", HIDDEN)
def test_hidden_effect_is_named_recovered_and_closes_the_gap(cases, hidden):
    """The right effect is named; its parameter is within its stderr or 15 % of the truth; the
    RMS gap to the noise-free truth shrinks by at least 50 % from the base refit."""
    check_named_recovered_and_closed(cases[hidden], hidden)


def test_rate_law_is_not_grouped_with_the_lag(cases):
    """With both velocities the screen does not group load_cell_lag and toughness_rate (the
    hidden lag's side: test_discrepancy_twin_sensor.py)."""
    check_lag_and_rate_not_grouped(cases["toughness_rate"][1])


def test_viscoelastic_and_rate_law_are_told_apart(cases):
    """With both velocities, a hidden Prony term (loading stiffness) and a hidden speed law of
    the toughness (plateau and drop) are each named right: not the other, not grouped with it,
    and the other scores lower on the screen."""
    pair = set(HIDDEN)
    for hidden in pair:
        result = cases[hidden][1]
        other = (pair - {hidden}).pop()
        scores = {d["name"]: abs(d["score"]) for d in result["screen"]}
        print(f"hidden {hidden}: named {result['effect']}, |z| {scores[hidden]:.1f} against "
              f"{other} {scores[other]:.1f}; groups {result['indistinguishable']}")
        assert result["effect"] == hidden
        assert scores[hidden] > scores[other]
        assert not any(pair <= set(g) for g in result["indistinguishable"])
