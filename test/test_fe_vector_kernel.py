"""The vectorised one-point element kernel against the NumPy reference, lane by lane: random
deformations in every lane position and a partial last block, dead, damaged and inverted
elements, warm and bad warm starts of the eigen-solver; and the polynomial exp and log."""
import math

import numpy as np
import pytest
from numba import njit

from corneal_cut_sim.fe import lanes
from corneal_cut_sim.fe.kernels import element_forces
from corneal_cut_sim.fe.material import CorneaMaterial
from corneal_cut_sim.fe.mesh import box_mesh
from corneal_cut_sim.fe.model import build_model
from corneal_cut_sim.fe.reference import element_forces_reference, pk2_reference

RTOL = 1e-10  # forces, relative to the largest element force


L = lanes.LANES


def _setup(shape=(5, 4, 3), seed=0, amp=0.08):
    """A box of 60 elements (3 full blocks of 16 lanes and a partial one), every element
    deformed by its own random gradient (the nodes moved at random, up to amp of the element
    size)."""
    mesh = box_mesh(*shape, (shape[0] * 1e-4, shape[1] * 1e-4, shape[2] * 1e-4))
    mat = CorneaMaterial(poisson=0.45)
    model = build_model(mesh, mat)
    rng = np.random.default_rng(seed)
    x = mesh.nodes @ (np.eye(3) + 0.05 * rng.standard_normal((3, 3))).T
    x = x + amp * 1e-4 * rng.standard_normal(x.shape)
    return mesh, mat, model, x


def _state(ne, frames=None):
    return {"fe": np.zeros((ne, 8, 3)), "frames": np.tile(np.eye(3).ravel(), (ne, 1, 1))
            if frames is None else frames, "e_int": np.zeros(ne), "e_strain": np.zeros(ne),
            "sig_vm": np.zeros(ne), "dt_e": np.zeros(ne), "dmg": np.zeros(ne),
            "eps0": np.full(ne, -1.0)}


def _run(model, x, st, alive=None, failure=False, v=None, dt_prev=0.0):
    m = model
    ne = m.mesh.n_elems
    alive = np.ones(ne, np.uint8) if alive is None else alive
    v = np.zeros_like(x) if v is None else v
    return element_forces(m.mesh.nodes, m.mesh.elems, m.dndx, m.wdet, m.gamma, m.hg_scale,
                          m.char_len, m.rho_e, m.params, m.eps_f, m.elem_blocks, failure, x, v,
                          dt_prev, alive,
                          st["fe"], st["frames"], st["e_int"], st["e_strain"], st["sig_vm"],
                          st["dt_e"], st["dmg"], st["eps0"])


def _reference(model, mat, x):
    """Forces (ne, 8, 3), stored + hourglass energy (ne,), von Mises Cauchy stress (ne,) and
    critical step (ne,) from the formulas."""
    m = model
    X, conn = m.mesh.nodes, m.mesh.elems
    fe = element_forces_reference(x, X, conn, m.dndx, m.wdet, m.gamma, m.hg_scale, mat)
    br = mat.b * mat.r
    ne = conn.shape[0]
    energy, svm, dt = np.zeros(ne), np.zeros(ne), np.zeros(ne)
    for e in range(ne):
        F = x[conn[e]].T @ m.dndx[e, 0]
        S, w = pk2_reference(F, mat)
        J = np.linalg.det(F)
        sig = F @ S @ F.T / J
        dev = sig - np.trace(sig) / 3 * np.eye(3)
        svm[e] = math.sqrt(1.5 * np.sum(dev * dev))
        lam = np.linalg.eigvalsh(F.T @ F)
        h = 0.5 * np.log(lam)
        d = h - h.mean()
        evm = math.sqrt(2.0 / 3.0 * d @ d)
        g_tan = mat.a_pa * br * math.exp(br * evm) / 3.0
        q = m.gamma[e] @ (x[conn[e]] - X[conn[e]])
        energy[e] = w * m.wdet[e, 0] + 0.5 * m.hg_scale[e] * g_tan * np.sum(q * q)
        mw = mat.bulk_modulus * math.cosh(br * evm) + 4.0 / 3.0 * g_tan
        dt[e] = m.char_len[e] * min(1.0, math.sqrt(lam.min())) / math.sqrt(mw / m.rho_e[e])
    return fe, energy, svm, dt


def test_every_lane_matches_reference():
    """60 elements: every lane position, a partial last block; forces to 1e-10 of the largest,
    energy, stress and the critical step to 1e-10 relative each."""
    mesh, mat, model, x = _setup()
    assert mesh.n_elems % lanes.LANES != 0 and mesh.n_elems > 3 * lanes.LANES
    st = _state(mesh.n_elems)
    dt_min, n_inv, first_inv, e_hg = _run(model, x, st)
    fe, energy, svm, dt = _reference(model, mat, x)
    assert n_inv == 0 and first_inv == mesh.n_elems
    assert np.abs(st["fe"] - fe).max() < RTOL * np.abs(fe).max()
    np.testing.assert_allclose(st["e_strain"], energy, rtol=RTOL)
    np.testing.assert_allclose(st["sig_vm"], svm, rtol=1e-9)  # svm via the reference's S
    np.testing.assert_allclose(st["dt_e"], dt, rtol=RTOL)
    assert dt_min == st["dt_e"].min()
    assert e_hg > 0
    # the frames are the eigenvectors of C, orthonormal
    fr = st["frames"][:, 0].reshape(-1, 3, 3)
    np.testing.assert_allclose(np.einsum("eji,ejk->eik", fr, fr),
                               np.tile(np.eye(3), (mesh.n_elems, 1, 1)),
                               atol=1e-13)


def test_warm_and_bad_warm_start():
    """From the frames of the last evaluation after a small increment, and from random
    rotations (a bad warm start that needs many sweeps): the same forces as the reference."""
    mesh, mat, model, x = _setup(seed=1)
    st = _state(mesh.n_elems)
    _run(model, x, st)
    rng = np.random.default_rng(2)
    x2 = x + 1e-9 * rng.standard_normal(x.shape)
    _run(model, x2, st)
    fe2 = element_forces_reference(x2, mesh.nodes, mesh.elems, model.dndx, model.wdet,
                                   model.gamma, model.hg_scale, mat)
    assert np.abs(st["fe"] - fe2).max() < RTOL * np.abs(fe2).max()
    q, _ = np.linalg.qr(rng.standard_normal((mesh.n_elems, 3, 3)))
    bad = _state(mesh.n_elems, q.reshape(mesh.n_elems, 1, 9).copy())
    _run(model, x2, bad)
    assert np.abs(bad["fe"] - fe2).max() < RTOL * np.abs(fe2).max()


def test_dead_damaged_and_inverted_lanes():
    """Dead elements keep their forces and frames and get an infinite step; a damage D scales
    the forces by 1 - D; an inverted element is reported and leaves its neighbours' lanes
    alone."""
    mesh, mat, model, x = _setup(seed=3)
    ne = mesh.n_elems
    ref = _state(ne)
    _run(model, x, ref)
    alive = np.ones(ne, np.uint8)
    dead = np.array([0, L - 1, 2 * L, ne - 1])  # first and last lanes of blocks, the partial one
    alive[dead] = 0
    st = _state(ne)
    st["fe"][dead] = 7.0
    st["frames"][dead] = 3.0
    st["dmg"][[1, L + 2]] = 0.25
    _run(model, x, st, alive=alive)
    live = alive == 1
    assert np.all(st["fe"][dead] == 7.0) and np.all(st["frames"][dead] == 3.0)
    assert np.all(np.isinf(st["dt_e"][dead]))
    scale = np.ones(ne)
    scale[[1, L + 2]] = 0.75
    want = ref["fe"] * scale[:, None, None]
    assert np.abs(st["fe"][live] - want[live]).max() < 1e-14 * np.abs(want).max()
    np.testing.assert_allclose(st["sig_vm"][live], (ref["sig_vm"] * scale)[live], rtol=1e-14)
    # invert element L + 4 (lane 4 of the second block), its nodes reflected through its
    # centroid: it and its neighbours are reported, the others are not touched
    xi = x.copy()
    inv_e = L + 4
    nodes = mesh.elems[inv_e]
    touched = np.isin(mesh.elems, nodes).any(axis=1)
    others = np.flatnonzero(~touched)
    c = xi[nodes].mean(axis=0)
    xi[nodes] = c - 0.5 * (xi[nodes] - c)
    det = np.array([np.linalg.det(xi[el].T @ g[0]) for el, g in zip(mesh.elems, model.dndx)])
    assert det[inv_e] < 0 and np.all(det[others] > 0)
    inv = _state(ne)
    _, n_inv, first_inv, _ = _run(model, xi, inv)
    assert n_inv == np.sum(det <= 0) and first_inv == np.flatnonzero(det <= 0)[0]
    assert np.abs(inv["fe"][others] - ref["fe"][others]).max() < 1e-14 * np.abs(ref["fe"]).max()


def test_failure_onset_set():
    """With failure on, exactly the elements whose von Mises stress reaches A get damage 1
    (eps_f = 0) and zero force."""
    mesh, mat, model, x = _setup(seed=4, amp=0.3)
    _, _, svm, _ = _reference(model, mat, x)
    A = float(np.median(svm)) * 1.0001
    mat_f = CorneaMaterial(poisson=0.45, failure_stress_pa=A)
    model_f = build_model(mesh, mat_f)
    st = _state(mesh.n_elems)
    _run(model_f, x, st, failure=True)
    hit = svm >= A
    assert 0 < hit.sum() < mesh.n_elems
    np.testing.assert_array_equal(st["dmg"] == 1.0, hit)
    assert np.all(st["fe"][hit] == 0.0) and np.all(np.abs(st["fe"][~hit]).max(axis=(1, 2)) > 0)


def test_work_of_the_forces():
    """e_int grows by the trapezoidal work dt/2 (f_old + f_new) . v of each element."""
    mesh, mat, model, x = _setup(seed=5)
    st = _state(mesh.n_elems)
    _run(model, x, st)
    f_old = st["fe"].copy()
    rng = np.random.default_rng(6)
    v = rng.standard_normal(x.shape)
    x2 = x + 1e-6 * v
    _run(model, x2, st, v=v, dt_prev=1e-6)
    ve = v[mesh.elems]
    want = 0.5e-6 * np.einsum("eai,eai->e", f_old + st["fe"], ve)
    np.testing.assert_allclose(st["e_int"], want, rtol=1e-12)


@njit
def _lanes_math(v):
    """log, exp, expm1 of v (n,) and log3 of the consecutive triples of v (n a multiple of 3)."""
    out = np.empty((v.size, 4))
    for i in range(v.size):
        out[i, 0] = lanes.log(v[i])
        out[i, 1], out[i, 2] = lanes.exp_expm1(v[i])
    for i in range(0, v.size - 2, 3):
        out[i, 3], out[i + 1, 3], out[i + 2, 3] = lanes.log3(v[i], v[i + 1], v[i + 2])
    return out


@njit
def _fma_all(a, b, c):
    out = np.empty_like(a)
    for i in range(a.size):
        out[i] = lanes.fma(a[i], b[i], c[i])
    return out


def test_fma_rounds_once():
    """lanes.fma is a b + c rounded once: the exact product-sum (fractions) rounded to the
    nearest float, on triples where a b + c rounded twice differs from it."""
    from fractions import Fraction
    rng = np.random.default_rng(11)
    a, b = rng.uniform(-2, 2, 4000), rng.uniform(-2, 2, 4000)
    c = -a * b * (1.0 + rng.uniform(-1e-8, 1e-8, 4000))  # cancellation: the product's low bits
    got = _fma_all(a, b, c)
    want = np.array([float(Fraction(x) * Fraction(y) + Fraction(z)) for x, y, z in zip(a, b, c)])
    np.testing.assert_array_equal(got, want)
    assert np.count_nonzero(got != a * b + c) > 1000  # fused, not a product then a sum


@pytest.mark.parametrize("kind", ["log", "log3", "exp"])
def test_polynomial_exp_log_within_two_ulp(kind):
    rng = np.random.default_rng(7)
    if kind in ("log", "log3"):
        v = np.concatenate([np.exp(rng.uniform(-600, 600, 20001)), rng.uniform(0.5, 2.0, 20001),
                            1.0 + rng.uniform(-1e-6, 1e-6, 20001), [1.0, 2.0, 0.5]])
        got, want = _lanes_math(v)[:, 0 if kind == "log" else 3], np.log(v)
        err = np.abs(got - want) / np.maximum(np.abs(want), np.finfo(float).tiny)
        assert err[v == 1.0].max() == 0.0
    else:
        v = np.concatenate([rng.uniform(-700, 700, 20000), rng.uniform(-1e-3, 1e-3, 20000),
                            rng.uniform(-1e-12, 1e-12, 2000), [0.0]])
        out = _lanes_math(v)
        err = np.maximum(np.abs(out[:, 1] / np.exp(v) - 1.0),
                         np.abs(out[:, 2] - np.expm1(v)) / np.maximum(np.abs(np.expm1(v)), 1e-300))
        err[v == 0.0] = abs(out[v == 0.0, 2]).max()
    assert err.max() < 4.5e-16
