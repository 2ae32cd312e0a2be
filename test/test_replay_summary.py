"""The replay's summary and figure from what a replay received (no ROS, no FE): synthetic
wrenches on a synthetic bag, with a known puncture drop, plateau or neither."""
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
import pytest

from corneal_cut_sim.analysis.features import extract_pqrst
from corneal_cut_sim.errors import OutputPathError
from corneal_cut_sim.bags import replay
from corneal_cut_sim.bags.summary import ReplayResult, Wrench

START_NS = 10_000_000_000
APPROACH_M = 0.2e-3


@dataclass
class FakeBag:
    """What ReplayResult reads of a PoseBag: stamps, tips, orientation (+x: the blade axis)."""

    stamp_ns: np.ndarray
    tip_m: np.ndarray
    quaternion: np.ndarray
    scen: dict = field(default_factory=dict)
    path: str = "synthetic_bag"
    storage: str = "mcap"

    def __len__(self):
        return len(self.stamp_ns)

    def scenario(self):
        return self.scen


def _replayed(knots_mm, knots_n, v=2e-3, travel_m=3.6e-3, hold_s=0.1, rate=200.0):
    """A ReplayResult: approach, insertion, hold and retract along +x at v; one wrench per pose
    with the axial force interpolated at the knots (insertion mm from contact, N)."""
    t_move = (APPROACH_M + travel_m) / v
    t = np.arange(int(round((2 * t_move + hold_s) * rate)) + 1) / rate
    s = np.where(t <= t_move, v * t, np.maximum(v * t_move - v * (t - t_move - hold_s), 0.0))
    s = np.minimum(s, v * t_move)
    origin = np.array([-3e-3, 0.0, 0.4e-3])
    tips = origin + s[:, None] * np.array([1.0, 0.0, 0.0])
    stamps = START_NS + np.round(t * 1e9).astype(np.int64)
    bag = FakeBag(stamps, tips, np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1)),
                  {"approach_m": APPROACH_M, "velocity_m_s": v, "iop_pa": 2000.0})
    x_mm = (s - APPROACH_M) * 1e3
    f = np.interp(x_mm, knots_mm, knots_n, left=0.0, right=0.0)
    f[t > t_move + hold_s] = 0.0  # the retract pulls nothing
    res = ReplayResult(bag, "fast")
    res.wrenches = [Wrench(int(st), "eye", np.array([-fk, 0.0, 0.0]), np.zeros(3))
                    for st, fk in zip(stamps, f)]
    return res, f


#: the simulated curve's shape: the puncture drops 96 % of the peak, then the force climbs
#: back over the cutting phase (no flat plateau) and falls to zero past full width
CLIMB = ([0.0, 0.4, 0.41, 0.45, 1.6, 1.7, 3.4], [0.0, 0.25, 0.01, 0.05, 0.22, 0.22, 0.0])
#: the paper's shape: a 12 % drop, a flat plateau to R at 1.6 mm, the fall to zero
FLAT = ([0.0, 0.5, 0.55, 1.6, 3.4], [0.0, 0.24, 0.211, 0.211, 0.0])


def test_a_puncture_drop_is_reported_without_a_plateau():
    """The bug: a 96 % drop printed as "no puncture drop" because no plateau followed it."""
    res, _ = _replayed(*CLIMB)
    feats = res.features()
    assert feats["drop_fraction"] == pytest.approx(0.96, abs=0.005)
    assert feats["peak_force_n"] == pytest.approx(0.25, abs=1e-3)
    text = res.summary()
    assert "no puncture" not in text
    assert "drop P->Q 96." in text
    assert "P       0.2500 N at t = 0.300 s, insertion 0.400 mm (puncture peak)" in text
    assert "plateau none: the force does not stay within 15 %" in text
    # the cutting force over Q..full width (1.6 mm), as validate reports it
    cut = [line for line in text.splitlines() if "cutting force" in line][0]
    mean = (0.04 * 0.5 * (0.01 + 0.05) + 1.15 * 0.5 * (0.05 + 0.22)) / 1.19  # trapezoids
    assert float(cut.split()[2]) == pytest.approx(mean, abs=3e-3)
    assert "PQRST shape no" in text


def test_a_flat_plateau_gives_every_point():
    res, f = _replayed(*FLAT)
    text = res.summary()
    feats = res.features()
    assert feats["has_pqrst"] and feats["drop_fraction"] == pytest.approx(0.121, abs=0.005)
    span_mm = (feats["r_insertion_m"] - feats["q_insertion_m"]) * 1e3
    assert span_mm == pytest.approx(1.05, abs=0.05)
    assert f"plateau {feats['plateau_force_n']:.4f} N from Q to R, over {span_mm:.3f} mm" in text
    assert feats["plateau_force_n"] == pytest.approx(0.211, abs=2e-3)
    assert feats["r_insertion_m"] == pytest.approx(1.6e-3, abs=0.05e-3)
    for start in ("onset ", "P ", "Q ", "R ", "S ", "T ", "PQRST shape yes"):
        start = "    " + start
        assert any(line.startswith(start) for line in text.splitlines()), start
    # the features are taken over the insertion and hold: the retract is left out
    tr = res.trace()
    part = res.insertion_trace()
    assert len(part) < len(tr) and np.all(np.diff(part.insertion_m) >= 0)
    assert part.insertion_m[-1] == pytest.approx(3.6e-3) and tr.insertion_m[-1] < 0
    np.testing.assert_allclose(tr.axial_force_n, f, atol=1e-15)
    ref = extract_pqrst(part.time_s, part.insertion_m, part.axial_force_n)
    assert feats["peak_time_s"] == ref.peak_time_s and feats["r_time_s"] == ref.r_time_s


def test_no_puncture_and_no_contact():
    res, _ = _replayed([0.0, 0.3, 1.0], [0.0, 0.1, 0.1], travel_m=0.3e-3)
    text = res.summary()
    assert "P, Q    none: no drop of 3 % or more after a peak (no puncture)" in text
    assert "cutting force n/a: the insertion ends at 0.300 mm" in text
    res, _ = _replayed([0.0, 1.0], [0.0, 0.0], travel_m=0.3e-3)
    assert "onset   none: the axial force never reaches 5 mN" in res.summary()


def test_replay_writes_the_force_curve(tmp_path):
    res, _ = _replayed(*CLIMB)
    out = tmp_path / "out"
    out.mkdir()
    args = SimpleNamespace(out=str(out), bag="synthetic_bag", bag_scenario=True, node_arg=[])
    replay._plot(args, res)
    png = out / replay.FORCE_CURVE_PNG
    import matplotlib.image as mpimg
    img = mpimg.imread(png)
    assert png.stat().st_size > 20_000 and img.shape[1] > 600
    assert len(np.unique(img[..., :3].reshape(-1, 3), axis=0)) > 10
    missing = SimpleNamespace(out=str(tmp_path / "gone"), bag="b", bag_scenario=True, node_arg=[])
    with pytest.raises(OutputPathError, match="gone"):  # one error line; the bag is kept
        replay._plot(missing, res)
