"""The Prony overstress (fe.viscoelastic) against linear viscoelasticity: one element in
homogeneous simple shear (every node prescribed) relaxes after a step as the Prony sum and
follows the analytic response of a constant shear rate; a free block dissipates >= 0 and its
energy balance closes with the dissipation in it; absent, the step's forces are the element
kernel's to the bit; the stable step shrinks by 1 / sqrt(1 + sum g); a quasi-static solve
finds the relaxed equilibrium; the config fields."""
import math

import numpy as np
import pytest
import yaml

from corneal_cut_sim.config import build_config, plain
from corneal_cut_sim.errors import ConfigError
from corneal_cut_sim.fe import kernels as K
from corneal_cut_sim.fe.errors import FEInputError
from corneal_cut_sim.fe.material import CorneaMaterial
from corneal_cut_sim.fe.mesh import box_mesh
from corneal_cut_sim.fe.model import Loads, build_model
from corneal_cut_sim.fe.solver import ExplicitSolver
from corneal_cut_sim.fe.stepper import forces
from corneal_cut_sim.fe.team import new_team
from fe_helpers import distorted_box, ramp

H = 1e-3  # element size (m)
G = (0.3, 0.2)
TAU = (0.02, 0.1)


def _shear_solver(material, gamma, amplitude):
    """One cube element, every node prescribed to simple shear u_x = gamma z amp(t)."""
    mesh = box_mesh(1, 1, 1, (H, H, H))
    disp = np.zeros((mesh.n_nodes, 3))
    disp[:, 0] = gamma * mesh.nodes[:, 2]
    loads = Loads(prescribed=[("all", "xyz", disp)], bc_amplitude=amplitude)
    model = build_model(mesh, material, loads, mass_scale_factor=1e4)
    s = ExplicitSolver(model, damping=0.0)
    top = mesh.node_sets["z1"] * 3  # x dofs of the top face
    return s, top


def _shear_stress(s, top):
    """Shear stress (Pa) on the top face: its x reactions over the area."""
    return s.reaction(top) / (H * H)


def _run(s, top, times):
    out = []
    for t in times:
        s.advance_to(t)
        out.append(_shear_stress(s, top))
    return np.array(out)


def test_step_strain_relaxes_as_the_prony_sum():
    """A shear step of 1e-4 (over 0.1 ms) then held: tau_xz(t) = G0 gamma (1 + sum g_i
    exp(-t / tau_i)) within 0.3 % of the initial stress (the exact response to the 0.1 ms ramp,
    also at the sample times, within 0.2 %; small strain: the exponential law is linear there
    to 0.2 %)."""
    mat = CorneaMaterial(prony_g=G, prony_tau_s=TAU)
    gamma, t1 = 1e-4, 1e-4
    s, top = _shear_solver(mat, gamma, ramp(t1))
    times = t1 + np.array([1e-3, 5e-3, 0.01, 0.02, 0.05, 0.1, 0.2, 0.3])
    got = _run(s, top, times)
    g0 = mat.shear_modulus0
    step = g0 * gamma * (1.0 + sum(g * np.exp(-(times - t1 / 2) / tau) for g, tau in zip(G, TAU)))
    ramped = g0 * gamma * (1.0 + sum(g * tau / t1 * (1 - math.exp(-t1 / tau))
                                     * np.exp(-(times - t1) / tau) for g, tau in zip(G, TAU)))
    print("relaxation tau_xz / (G0 gamma):", np.round(got / (g0 * gamma), 5))
    ref = g0 * gamma * (1 + sum(G))
    assert np.max(np.abs(got - ramped)) < 2e-3 * ref
    assert np.max(np.abs(got - step)) < 3e-3 * ref
    # relaxing to the hyperelastic response: the same run without the series
    s0, top0 = _shear_solver(CorneaMaterial(), gamma, ramp(t1))
    relaxed = _run(s0, top0, times[-1:])[0]
    assert got[-1] == pytest.approx(relaxed * step[-1] / (g0 * gamma), rel=1e-3)
    assert got[0] > 1.45 * relaxed


def test_constant_shear_rate_gives_the_linear_viscoelastic_stress():
    """Shear at a constant rate gdot = 5e-4 / s over 0.4 s: the overstress (the run less the
    same run without the series) is sum_i g_i G0 gdot tau_i (1 - exp(-t / tau_i)) within 0.5 %
    of its end value."""
    gamma, t_ramp = 2e-4, 0.4
    gdot = gamma / t_ramp
    times = np.linspace(0.02, t_ramp, 12)
    mat = CorneaMaterial(prony_g=G, prony_tau_s=TAU)
    s, top = _shear_solver(mat, gamma, ramp(t_ramp))
    s0, top0 = _shear_solver(CorneaMaterial(), gamma, ramp(t_ramp))
    over = _run(s, top, times) - _run(s0, top0, times)
    g0 = mat.shear_modulus0
    exact = sum(g * g0 * gdot * tau * (1 - np.exp(-times / tau)) for g, tau in zip(G, TAU))
    print("overstress / exact:", np.round(over / exact, 5))
    assert np.max(np.abs(over - exact)) < 5e-3 * exact[-1]


def _block(material, rule="reduced"):
    mesh, _ = distorted_box(n=2, size=H, amp=0.1, seed=3)
    disp = np.zeros((mesh.node_sets["z1"].size, 3))
    disp[:, 2] = 0.05 * H
    disp[:, 0] = 0.03 * H
    loads = Loads(fixed=[("z0", "xyz")], prescribed=[("z1", "xyz", disp)],
                  bc_amplitude=(np.array([0.0, 0.05, 1.0]), np.array([0.0, 1.0, 1.0])))
    return ExplicitSolver(build_model(mesh, material, loads, mass_scale_factor=1e4, rule=rule),
                          damping=0.0)


def test_viscous_dissipation_is_positive_and_the_energy_balance_closes():
    """A free block (2^3 distorted elements, 2x2x2 Gauss points: its elastic part conserves
    energy exactly, as the one-point rule's hourglass control does not) stretched and sheared
    by 5 % / 3 % over 50 ms, then held: the dissipation never decreases and is > 0; the
    element work equals the stored energy (elastic and the branches') plus the dissipation to
    1e-4 of it; external work equals kinetic + internal (damping 0)."""
    s = _block(CorneaMaterial(prony_g=G, prony_tau_s=TAU), rule="full")
    diss = []
    for t in np.linspace(0.005, 0.2, 40):
        s.advance_to(t)
        diss.append(s.energies()["viscous"])
    e = s.energies()
    print({k: f"{v:.4g}" for k, v in e.items()})
    assert diss[0] > 0 and np.all(np.diff(diss) >= 0)
    assert e["viscous"] > 0.01 * e["internal"]
    assert e["internal"] == pytest.approx(e["strain"] + e["viscous"], rel=1e-4)
    assert abs(e["balance_error"]) < 2e-3 * e["external_work"]


def test_absent_prony_series_leaves_the_forces_to_the_element_kernel():
    """Without a series (or with g = 0) the state has no viscous rows and a step's forces are
    the element kernel's to the bit; with one they differ by the overstress."""
    def run(mat):
        s = _block(mat)
        s.advance_to(0.03)
        return s
    plain_s = run(CorneaMaterial())
    zero = run(CorneaMaterial(prony_g=(0.0,), prony_tau_s=(0.1,)))
    assert plain_s.visc_h.size == zero.visc_h.size == 0
    assert zero.model.prony_g.size == 0
    np.testing.assert_array_equal(plain_s.x, zero.x)
    for s, same in ((plain_s, True), (run(CorneaMaterial(prony_g=G, prony_tau_s=TAU)), False)):
        m, d = s.model.arrays, s.state
        a, b = s.snapshot(), s.snapshot()
        st_a = d._replace(**a)
        forces(m, st_a, s.dt, new_team())
        st_b = d._replace(**b)
        K.element_forces(m.X, m.conn, m.dndx, m.wdet, m.gamma, m.hg_scale, m.char_len,
                         m.rho_e, m.params, m.eps_f, m.elem_blocks, not m.has_cut, st_b.x,
                         st_b.v, s.dt, st_b.alive, st_b.fe, st_b.frames, st_b.e_int, st_b.e_strain,
                         st_b.sig_vm, st_b.dt_e, st_b.dmg, st_b.eps0)
        assert np.array_equal(st_a.fe, st_b.fe) == same
        assert np.array_equal(st_a.e_int, st_b.e_int) == same


def test_stable_step_shrinks_by_the_instantaneous_stiffening():
    """dt_crit with the series = without x 1 / sqrt(1 + sum g), in critical_dt and in the
    stepper's clock; a fixed step between the two is refused."""
    g = (1.5, 1.5)
    with_v = _block(CorneaMaterial(prony_g=g, prony_tau_s=TAU))
    without = _block(CorneaMaterial())
    factor = 1.0 / math.sqrt(1.0 + sum(g))
    assert with_v.critical_dt() == pytest.approx(factor * without.critical_dt(), rel=1e-12)
    for s in (with_v, without):
        s.step(5)
    assert with_v.clock[K.CK_DTCRIT] == pytest.approx(factor * without.clock[K.CK_DTCRIT],
                                                      rel=1e-3)
    assert with_v.dt_e.max() < 0.51 * without.dt_e.max()
    mid = 0.8 * without.critical_dt()
    model = with_v.model
    with pytest.raises(FEInputError, match="above the stable"):
        ExplicitSolver(model, dt_fixed=mid)
    ExplicitSolver(without.model, dt_fixed=mid)


def test_config_fields_round_trip_and_bad_values(tmp_path):
    """prony_g / prony_tau_s in a scenario YAML: read, written by plain() and read back to the
    same material; one number is a series of one term; bad values name the field."""
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump({"material": {"prony_g": [0.3, 0.1],
                                                 "prony_tau_s": [0.5, 5.0]}}))
    cfg = build_config(path)
    assert cfg.material.prony_g == (0.3, 0.1) and cfg.material.prony_tau_s == (0.5, 5.0)
    again = tmp_path / "again.yaml"
    again.write_text(yaml.safe_dump(plain(cfg)))
    assert build_config(again).material == cfg.material
    one = build_config(overrides={"material.prony_g": 0.2, "material.prony_tau_s": 0.5})
    assert one.material.prony_g == (0.2,)
    for bad, word in (({"material.prony_g": [0.2, 0.1], "material.prony_tau_s": [0.5]},
                       "one value per Prony term"),
                      ({"material.prony_g": [-0.1], "material.prony_tau_s": [0.5]}, ">= 0"),
                      ({"material.prony_g": [0.1], "material.prony_tau_s": [0.0]}, "> 0 \\(s\\)"),
                      ({"material.prony_g": ["x"], "material.prony_tau_s": [0.5]},
                       "prony_g\\[0\\] must be a number")):
        with pytest.raises(ConfigError, match=word):
            build_config(overrides=bad)
    with pytest.raises(FEInputError, match="prony_tau_s"):
        CorneaMaterial(prony_g=(0.1,), prony_tau_s=(math.nan,))
    with pytest.raises(FEInputError, match="at most 8 Prony terms"):
        CorneaMaterial(prony_g=(0.1,) * 9, prony_tau_s=(1.0,) * 9)


def test_quasi_static_solve_finds_the_relaxed_equilibrium():
    """A pressurised block solved quasi-statically with the series lands on the equilibrium of
    the hyperelastic law alone (to the solve's tolerance), its branches at rest there."""
    def solved(material):
        mesh, _ = distorted_box(n=2, size=H, amp=0.1, seed=3)
        loads = Loads(pressures=[("z1", 2e4)], fixed=[("z0", "xyz")],
                      load_amplitude=ramp(1e-3))
        s = ExplicitSolver(build_model(mesh, material, loads, mass_scale_factor=1e4))
        s.solve_static(1e-3, tol=1e-7)
        return s
    plain_s = solved(CorneaMaterial())
    visc = solved(CorneaMaterial(prony_g=(1.0,), prony_tau_s=(10.0,)))
    u, u_v = plain_s.x - plain_s.X, visc.x - visc.X
    assert np.abs(u_v - u).max() < 1e-3 * np.abs(u).max()
    assert np.all(visc.visc_h == 0.0)
    # at rest at the current Green strain of each element's centre
    m = visc.model
    F = np.einsum("eai,eaj->eij", visc.x[m.conn], m.dndx[:, 0])
    E = 0.5 * (np.einsum("eki,ekj->eij", F, F) - np.eye(3))
    np.testing.assert_allclose(visc.visc_e, E[:, [0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]],
                               atol=1e-12)
    assert E[:, 2, 2].mean() < -1e-4  # compressed along z
