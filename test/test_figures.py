"""Figures: the validation grid and the run figure on synthetic PQRST curves (PNG written, not
trivial), the paper's reference values loaded from the bundled config, the 3-D frame render."""
from pathlib import Path

import numpy as np
import pytest
import yaml
from figure_helpers import synthetic_trace

from corneal_cut_sim.figures import plot_run, plot_surface_frame, plot_validation
from corneal_cut_sim.paper import load_paper_targets, paper_reference
from corneal_cut_sim.units import mmhg_to_pa


def _assert_png(path, min_bytes=20_000, min_colours=10):
    import matplotlib.image as mpimg
    assert path.stat().st_size > min_bytes
    img = mpimg.imread(path)
    assert img.shape[0] > 300 and img.shape[1] > 600
    assert len(np.unique(img[..., :3].reshape(-1, 3), axis=0)) > min_colours  # not one colour


@pytest.fixture(scope="module")
def grid():
    return {(v * 1e-3, mmhg_to_pa(p)): synthetic_trace(v * 1e-3, mmhg_to_pa(p), noise_n=2e-3, seed=p)
            for v in (1, 2) for p in (15, 16, 17, 18)}


def test_validation_figure(tmp_path, grid):
    png = tmp_path / "validation.png"
    feats = plot_validation(grid, png, title="synthetic")
    _assert_png(png, min_bytes=40_000)
    assert set(feats) == set(grid) and all(f.has_pqrst for f in feats.values())
    # the synthetic plateaus follow the paper's IOP ordering
    for v in (1e-3, 2e-3):
        plateaus = [feats[(v, mmhg_to_pa(p))].plateau_force_n for p in (15, 16, 17, 18)]
        assert np.all(np.diff(plateaus) > 0)


def test_validation_figure_partial_grid_and_time_axis(tmp_path, grid):
    png = tmp_path / "v.png"
    plot_validation({k: v for k, v in grid.items() if k[0] == 2e-3}, png, abscissa="time")
    _assert_png(png)


@pytest.mark.parametrize("bad,match", [({}, "at least one"),
                                       ({(2e-3, 2000.0): np.zeros((5, 12))}, "must be a Trace")])
def test_validation_bad_input(tmp_path, bad, match):
    with pytest.raises(ValueError, match=match):
        plot_validation(bad, tmp_path / "x.png")


@pytest.mark.parametrize("v,iop", [(2e-3, 15), (1e-3, 16)])
def test_run_figure_with_paper_marks(tmp_path, v, iop):
    png = tmp_path / "run.png"
    feats = plot_run(synthetic_trace(v, mmhg_to_pa(iop)), png, title="synthetic",
                     reference=paper_reference(v, mmhg_to_pa(iop)))
    assert feats.has_pqrst
    _assert_png(png)


def test_paper_reference_values():
    r = paper_reference(2e-3, mmhg_to_pa(15))
    assert r == {"full_width_at_m": 1.6e-3, "drop_fraction": 0.123, "plateau_n": 0.211}
    r = paper_reference(1e-3, mmhg_to_pa(17))
    assert r["plateau_range_n"] == (0.183, 0.287) and r["drop_fraction"] == 0.191
    assert paper_reference(3e-3, mmhg_to_pa(15)) == {"full_width_at_m": 1.6e-3}  # not stated


def test_bundled_targets_match_the_shared_reference():
    """config/paper_targets.yaml is a copy: same numbers as the project's reference file."""
    shared = Path(__file__).resolve().parents[2] / "shared" / "reference" / "paper_targets.yaml"
    if not shared.exists():
        pytest.skip("no shared reference file in this checkout")
    ref = yaml.safe_load(shared.read_text())
    t = load_paper_targets()
    assert t["r_insertion_m"] == ref["experiment"]["insertion_at_full_width_m"]
    assert t["full_width_m"] == ref["experiment"]["keratome_full_width_m"]
    assert t["drop_fraction"] == {1e-3: ref["drop_after_peak_fraction"]["v1_mm_s"],
                                  2e-3: ref["drop_after_peak_fraction"]["v2_mm_s"]}
    for (v, p), f in t["cutting_force_n"].items():
        key = f"v{v * 1e3:.0f}_mm_s"
        assert f == ref["cutting_force_n"][key][f"iop{p / 133.322387415:.0f}"]
    assert t["peak_ratio_18_over_15_at_2mm_s"] == ref["iop_effect"]["peak_force_ratio_18_over_15_at_v2"]


def test_surface_frame_render(tmp_path):
    g = np.stack(np.meshgrid(np.linspace(-1, 1, 9), np.linspace(-1, 1, 9), indexing="ij"), -1)
    g = g.reshape(-1, 2) * 3e-3
    verts = np.column_stack([g, 1e-3 - 30.0 * (g ** 2).sum(1)])
    q = np.array([[i * 9 + j, (i + 1) * 9 + j, (i + 1) * 9 + j + 1, i * 9 + j + 1]
                  for i in range(8) for j in range(8)])
    tris = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    vm = np.geomspace(1e3, 1e6, len(verts))
    png = tmp_path / "frame.png"
    plot_surface_frame(verts, tris[4:], vm, png, cut_triangles=tris[:4], title="synthetic")
    _assert_png(png, min_bytes=20_000)
