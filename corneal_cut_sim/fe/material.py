"""Exponential corneal material of the paper (Eq. 1-3), as an objective Hencky hyperelastic law.

Paper: sigma = a (exp(b eps) - 1) (Eq. 1), E = a b exp(b eps) (Eq. 2), with eps the equivalent
strain of the principal strains (Eq. 3). Formulation used here (large deformation, objective):

* strain: Hencky h = 1/2 ln C, principal values h_k = ln(lambda_k);
* equivalent strain: eps_eq = kappa * sqrt(sum_{i<j} (h_i - h_j)^2); kappa = 2/3 as printed in
  Eq. 3 (``equivalent_strain='paper'``, default) or sqrt(2)/3, the von Mises equivalent strain
  (``'von_mises'``). With r = kappa / (sqrt(2)/3) (r = sqrt(2) for the paper form),
  eps_eq = r * eps_vm; in incompressible uniaxial tension eps_vm equals the axial strain, so the
  printed form gives sqrt(2) times it;
* energy (isotropic, so the Kirchhoff stress is tau = dW/dh):
  W = W_d(eps_vm) + K0/2 cosh(b r eps_vm) (ln J)^2, with W_d'(eps_vm) = a (exp(b r eps_vm) - 1).
  The von Mises Kirchhoff stress is sigma_eq = a (exp(b eps_eq) - 1) + K0/2 b r sinh(.) (ln J)^2:
  Eq. 1 at the equivalent strain plus a volumetric coupling that vanishes as J -> 1 (below
  1e-3 relative in the verification tests). Uniaxial tension therefore reproduces Eq. 1 in the
  axial Kirchhoff stress;
* volumetric: the bulk modulus stiffens with the shear response, K0 cosh(b r eps_vm), so the
  tissue stays nearly incompressible at large strain (a constant K would let the effective
  Poisson ratio fall towards 0 as the exponential shear stiffness grows). K0 follows from the
  small-strain shear modulus G0 = a b r / 3 and Poisson's ratio nu,
  K0 = 2 G0 (1 + nu) / (3 (1 - 2 nu)); small-strain Young's modulus E0 = 2 G0 (1 + nu).

Failure (Eq. 4): an element is deleted when its von Mises Cauchy stress reaches A; with a
fracture energy G_c > 0 it first softens, its stress scaled by (1 - D), D growing linearly with
the von Mises strain beyond the onset over eps_f = 2 G_c / (A h) (h the element length), and it is
deleted at D = 1 (crack band: the energy per unit cut area stays ~G_c as h changes).
Rate dependence: an optional Prony series (``prony_g``, ``prony_tau_s``), a viscoelastic
overstress on top of this law, which is then the relaxed (long-term) response (fe.viscoelastic).
"""
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from corneal_cut_sim.fe import lanes
from corneal_cut_sim.fe.eig3 import eigh3
from corneal_cut_sim.fe.errors import FEInputError
from corneal_cut_sim.fe.lanes import dot3, fma
from corneal_cut_sim.fe.viscoelastic import MAX_TERMS

KAPPA = {"paper": 2.0 / 3.0, "von_mises": math.sqrt(2.0) / 3.0}

# layout of the flat parameter vector passed to kernels: the constitutive constants and the
# failure stress A (Pa)
P_A, P_B, P_R, P_K, P_G0, P_FAIL = 0, 1, 2, 3, 4, 5
N_PARAMS = 6


@dataclass(frozen=True)
class CorneaMaterial:
    """Material constants, SI units.

    a_pa: Eq. 1 stress scale a (Pa); b: Eq. 1 exponent b (-); poisson: small-strain Poisson's
    ratio (-); density_kg_m3 (kg/m^3); failure_stress_pa: Eq. 4 failure stress A (Pa): of the
    posterior layer where the blade cuts (puncture_layer_m), else the elements' von Mises stress
    at failure; inf (the default): the tissue never fails; equivalent_strain: 'paper' (Eq. 3
    as printed) or 'von_mises'. fracture_energy_j_m2: energy per unit cut area released while
    an element that reached A softens to deletion (crack-band regularisation, for elements
    without a cut plane); 0 deletes at once, as in the paper's Eq. 4.

    The cut by the blade's edges (fracture, see fe.cut_points and fe.model.Loads):
    cutting_toughness_j_m2: G_c, the work (J/m^2) the edges do per unit area of cut surface; inf
    (the default): the edges never cut. cut_spacing_m: spacing (m) of the cut points on the
    blade's mid-plane (each carries the work G_c s^2); cut_rise_m: the edge's penetration (m)
    over which a point's traction rises to its peak; cut_release_m: the further penetration
    (m) over which it falls back to zero, when the point is cut (the cohesive process zone).
    Peak force per point 2 G_c s^2 / (rise + release): the work per unit area and the lengths
    of the law are the same on every mesh. puncture_layer_m: thickness t_L (m) of the posterior
    layer (Descemet's membrane and endothelium) whose cut points are not cut until the layer
    is punctured, when its stress, the blade's load on it over t_L^2, reaches A (Eq. 4: at the
    load A t_L^2 on any mesh, fe.model.Loads); 0 = no such layer. The defaults are the
    library's; the scenario's values come from the config files (corneal_cut_sim.config).

    The fitted IOP law (empirical, not physics; the FE core never reads it): at an IOP P the
    scenario cuts with G_c (P / P0)^k_G and punctures at A (P / P0)^k_A, P0 =
    iop_reference_pa (Pa), k_G = iop_exponent_toughness, k_A = iop_exponent_strength (-).
    An exponent of 0 leaves its strength as it is (the defaults: no law);
    corneal_cut_sim.scenario.iop_law applies it, once, where the session builds its model.

    The cutting-speed law (a candidate of the discrepancy workflow): at a blade speed v the
    scenario cuts with G_c (v / v0)^m, m = toughness_rate_exponent (-), v0 =
    toughness_reference_speed_m_s (m/s, > 0); m = 0 (the default) is rate-independent.
    corneal_cut_sim.scenario.rate_law applies it where the session builds its model.

    The Prony series (a candidate of the discrepancy workflow; fe.viscoelastic): prony_g, the
    terms' fractions g_i (-) of the small-strain shear modulus G0, and prony_tau_s, their
    relaxation times tau_i (s), one per term; at small strain the shear relaxation modulus is
    G0 (1 + sum_i g_i exp(-t / tau_i)). Empty: none (the default); a term of g_i = 0 is dropped.
    """

    a_pa: float = 0.22e6
    b: float = 32.88
    poisson: float = 0.49
    density_kg_m3: float = 1062.0
    failure_stress_pa: float = math.inf
    equivalent_strain: str = "paper"
    fracture_energy_j_m2: float = 0.0
    cutting_toughness_j_m2: float = math.inf
    cut_spacing_m: float = 3.0e-5
    cut_rise_m: float = 3.0e-5
    cut_release_m: float = 1.0e-4
    puncture_layer_m: float = 0.0
    iop_reference_pa: float = 0.0
    iop_exponent_toughness: float = 0.0
    iop_exponent_strength: float = 0.0
    prony_g: tuple = ()
    prony_tau_s: tuple = ()
    toughness_rate_exponent: float = 0.0
    toughness_reference_speed_m_s: float = 2.0e-3

    def __post_init__(self):
        for name in ("a_pa", "b", "density_kg_m3", "failure_stress_pa"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or math.isnan(v):
                raise FEInputError(f"material constant {name} must be a number, got {v!r}")
            if v <= 0:
                raise FEInputError(f"material constant {name} must be positive, got {v!r}")
        if not math.isfinite(self.a_pa) or not math.isfinite(self.b):
            raise FEInputError("material constants a_pa and b must be finite")
        if not (isinstance(self.fracture_energy_j_m2, (int, float))
                and math.isfinite(self.fracture_energy_j_m2) and self.fracture_energy_j_m2 >= 0):
            raise FEInputError("material constant fracture_energy_j_m2 must be finite and >= 0, "
                               f"got {self.fracture_energy_j_m2!r}")
        c = self.cutting_toughness_j_m2
        if not (isinstance(c, (int, float)) and not math.isnan(c) and c >= 0):
            raise FEInputError(f"material constant cutting_toughness_j_m2 must be >= 0, got {c!r}")
        for name, low in (("cut_spacing_m", 0.0), ("cut_release_m", 0.0), ("cut_rise_m", None),
                          ("puncture_layer_m", None)):
            r = getattr(self, name)
            ok = isinstance(r, (int, float)) and math.isfinite(r)
            ok = ok and (r > low if low is not None else r >= 0)
            if not ok:
                rel = "> 0" if low is not None else ">= 0"
                raise FEInputError(f"material constant {name} must be a length {rel} (m), "
                                   f"got {r!r}")
        for name in ("iop_reference_pa", "iop_exponent_toughness", "iop_exponent_strength"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise FEInputError(f"material constant {name} must be a finite number, got {v!r}")
        if (self.iop_exponent_toughness or self.iop_exponent_strength) \
                and not self.iop_reference_pa > 0:
            raise FEInputError("material constant iop_reference_pa must be > 0 (Pa) when an IOP "
                               f"exponent is set, got {self.iop_reference_pa!r}")
        m, v0 = self.toughness_rate_exponent, self.toughness_reference_speed_m_s
        if not (isinstance(m, (int, float)) and math.isfinite(m)):
            raise FEInputError(f"material constant toughness_rate_exponent must be a finite "
                               f"number, got {m!r}")
        if not (isinstance(v0, (int, float)) and math.isfinite(v0) and v0 > 0):
            raise FEInputError("material constant toughness_reference_speed_m_s must be > 0 "
                               f"(m/s), got {v0!r}")
        if not (isinstance(self.poisson, (int, float)) and -1.0 < self.poisson < 0.5):
            raise FEInputError(f"material poisson must lie in (-1, 0.5), got {self.poisson!r}")
        if self.equivalent_strain not in KAPPA:
            raise FEInputError(f"material equivalent_strain must be one of {sorted(KAPPA)}, "
                               f"got {self.equivalent_strain!r}")
        self._check_prony()

    def _check_prony(self):
        """prony_g / prony_tau_s: sequences of equal length, g finite >= 0, tau finite > 0;
        stored as tuples of floats, without the terms of g = 0."""
        terms = {}
        for name in ("prony_g", "prony_tau_s"):
            seq = getattr(self, name)
            if not isinstance(seq, (tuple, list)) or any(
                    isinstance(v, bool) or not isinstance(v, (int, float, np.floating))
                    or not math.isfinite(v) for v in seq):
                raise FEInputError(f"material constant {name} must be a list of finite numbers, "
                                   f"got {seq!r}")
            terms[name] = tuple(float(v) for v in seq)
            object.__setattr__(self, name, terms[name])
        g, tau = terms["prony_g"], terms["prony_tau_s"]
        if len(g) > MAX_TERMS:
            raise FEInputError(f"material constants prony_g / prony_tau_s: at most {MAX_TERMS} "
                               f"Prony terms, got {len(g)}")
        if len(g) != len(tau):
            raise FEInputError(f"material constants prony_g and prony_tau_s must have one value "
                               f"per Prony term, got {len(g)} and {len(tau)}")
        if any(v < 0 for v in g):
            raise FEInputError(f"material constant prony_g must be >= 0 (fractions of the "
                               f"small-strain shear modulus), got {g!r}")
        if any(v <= 0 for v in tau):
            raise FEInputError(f"material constant prony_tau_s must be > 0 (s), got {tau!r}")
        on = [k for k, v in enumerate(g) if v > 0]  # a term with g = 0 is no term
        object.__setattr__(self, "prony_g", tuple(g[k] for k in on))
        object.__setattr__(self, "prony_tau_s", tuple(tau[k] for k in on))

    @property
    def r(self):
        """eps_eq / eps_vm: sqrt(2) for the paper's Eq. 3, 1 for von Mises."""
        return KAPPA[self.equivalent_strain] / KAPPA["von_mises"]

    @property
    def shear_modulus0(self):
        """Small-strain shear modulus G0 = a b r / 3 (Pa)."""
        return self.a_pa * self.b * self.r / 3.0

    @property
    def bulk_modulus(self):
        """Small-strain bulk modulus K0 = 2 G0 (1 + nu) / (3 (1 - 2 nu)) (Pa)."""
        return 2.0 * self.shear_modulus0 * (1.0 + self.poisson) / (3.0 * (1.0 - 2.0 * self.poisson))

    @property
    def youngs_modulus0(self):
        """Small-strain Young's modulus E0 = 2 G0 (1 + nu) (Pa)."""
        return 2.0 * self.shear_modulus0 * (1.0 + self.poisson)

    def equivalent_stress(self, eps_eq):
        """Eq. 1: a (exp(b eps_eq) - 1) in Pa."""
        return self.a_pa * np.expm1(self.b * np.asarray(eps_eq))

    def params(self):
        """Flat parameter vector (N_PARAMS,) for the kernels."""
        p = np.zeros(N_PARAMS)
        p[P_A], p[P_B], p[P_R] = self.a_pa, self.b, self.r
        p[P_K], p[P_G0] = self.bulk_modulus, self.shear_modulus0
        p[P_FAIL] = self.failure_stress_pa
        return p


@njit(cache=True, inline="always", error_model="numpy")
def principal_response(w0, w1, w2, n00, n10, n20, n01, n11, n21, n02, n12, n22, det, p):
    """The material's response from the eigenvalues w (3,) of C and its unit eigenvectors
    (n0k, n1k, n2k) of wk, det = det F > 0, p the parameter vector. Branch-free (the
    vectorised kernel runs it across lanes), four divisions: 1 / det (1 / w_k from it, as
    w0 w1 w2 = det^2), the three logs, 1 / exp and 1 / (b r eps_vm). Returns
    (S00, S11, S22, S01, S02, S12, W, sigma_vm, G_tangent, M_wave, w_min, eps_vm) as
    :func:`hencky_stress`.
    """
    a, b, r, kb = p[0], p[1], p[2], p[3]
    idet = 1.0 / det
    iw = idet * idet  # 1 / (w0 w1 w2)
    l0, l1, l2 = lanes.log3(w0, w1, w2)
    h0, h1, h2 = 0.5 * l0, 0.5 * l1, 0.5 * l2
    trh = h0 + h1 + h2
    d0, d1, d2 = h0 - trh / 3.0, h1 - trh / 3.0, h2 - trh / 3.0
    evm = math.sqrt(2.0 / 3.0 * (d0 * d0 + d1 * d1 + d2 * d2))
    br = b * r
    x = br * evm
    ex, em1 = lanes.exp_expm1(x)
    iex = 1.0 / ex
    tiny = x < 1e-8
    ix = 1.0 / max(x, 1e-300)
    # W_d'(evm) / evm = a b r expm1(x) / x and W_d; series below x = 1e-8
    ratio = a * br * (1.0 + 0.5 * x) if tiny else a * br * (em1 * ix)
    wd = 0.5 * a * br * evm * evm if tiny else a / br * (em1 - x)
    # sinh(x) / x, its series below x = 1e-3
    sh_series = 1.0 + x * x / 6.0 * (1.0 + x * x / 20.0)
    sh_closed = 0.5 * (ex - iex) * ix
    shx = sh_series if x < 1e-3 else sh_closed
    chx = 0.5 * (ex + iex)
    # dW/d evm / evm, including the volumetric coupling K0/2 d cosh/d evm (ln J)^2
    dw_over_e = ratio + 0.5 * kb * br * br * shx * trh * trh
    sig_eq = dw_over_e * evm  # von Mises Kirchhoff stress
    g_tan = a * br * ex / 3.0
    coef = 2.0 / 3.0 * dw_over_e
    kcur = kb * chx
    pk = kcur * trh
    t0, t1, t2 = coef * d0 + pk, coef * d1 + pk, coef * d2 + pk  # principal Kirchhoff
    s0, s1, s2 = t0 * (w1 * w2 * iw), t1 * (w0 * w2 * iw), t2 * (w0 * w1 * iw)  # t_k / w_k
    u0, u1, u2 = s0 * n00, s1 * n01, s2 * n02  # S = sum_k s_k n_k n_k^T, row 0 scaled
    r0, r1, r2 = s0 * n10, s1 * n11, s2 * n12  # row 1 scaled
    S00 = dot3(u0, u1, u2, n00, n01, n02)
    S11 = dot3(r0, r1, r2, n10, n11, n12)
    S22 = dot3(s0 * n20, s1 * n21, s2 * n22, n20, n21, n22)
    S01 = dot3(u0, u1, u2, n10, n11, n12)
    S02 = dot3(u0, u1, u2, n20, n21, n22)
    S12 = dot3(r0, r1, r2, n20, n21, n22)
    energy = wd + 0.5 * kcur * trh * trh
    # P-wave modulus of the current state for the stable step: K(eps) + 4/3 G_tangent
    m_wave = kcur + 4.0 / 3.0 * g_tan
    return (S00, S11, S22, S01, S02, S12, energy, sig_eq * idet, g_tan, m_wave,
            min(w0, min(w1, w2)), evm)


@njit(cache=True, inline="always")
def right_cauchy_green(f00, f01, f02, f10, f11, f12, f20, f21, f22):
    """(det F, C00, C11, C22, C01, C02, C12) of F given row-major."""
    det = dot3(f00, f01, f02, fma(f11, f22, -(f12 * f21)), fma(f12, f20, -(f10 * f22)),
               fma(f10, f21, -(f11 * f20)))
    return (det, dot3(f00, f10, f20, f00, f10, f20), dot3(f01, f11, f21, f01, f11, f21),
            dot3(f02, f12, f22, f02, f12, f22), dot3(f00, f10, f20, f01, f11, f21),
            dot3(f00, f10, f20, f02, f12, f22), dot3(f01, f11, f21, f02, f12, f22))


@njit(cache=True, error_model="numpy")
def hencky_stress(f00, f01, f02, f10, f11, f12, f20, f21, f22, p, frame):
    """Second Piola-Kirchhoff stress of the material at deformation gradient F.

    F given row-major (f_iJ), p the parameter vector, frame (9,) the principal directions of C
    (columns, row-major 3x3): read as the warm start of the eigen-solver and overwritten with
    the new ones. Returns
    (S00, S11, S22, S01, S02, S12, W, sigma_vm, G_tangent, M_wave, detF, lambda_min, eps_vm):
    S in Pa, W strain energy per reference volume (J/m^3), sigma_vm von Mises Cauchy stress (Pa),
    G_tangent the current tangent shear modulus (Pa) for the stable step, lambda_min the
    smallest principal stretch. M_wave (Pa) is the P-wave modulus for the stable step, eps_vm the
    von Mises equivalent Hencky strain. All zero but detF where det F <= 0.
    """
    det, c00, c11, c22, c01, c02, c12 = right_cauchy_green(f00, f01, f02, f10, f11, f12, f20,
                                                           f21, f22)
    if det <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, det, 0.0, 0.0
    w0, w1, w2, n00, n10, n20, n01, n11, n21, n02, n12, n22 = eigh3(
        c00, c01, c02, c11, c12, c22, frame[0], frame[3], frame[6], frame[1], frame[4], frame[7],
        frame[2], frame[5], frame[8])
    frame[0], frame[3], frame[6] = n00, n10, n20
    frame[1], frame[4], frame[7] = n01, n11, n21
    frame[2], frame[5], frame[8] = n02, n12, n22
    S00, S11, S22, S01, S02, S12, energy, svm, g_tan, m_wave, w_min, evm = principal_response(
        w0, w1, w2, n00, n10, n20, n01, n11, n21, n02, n12, n22, det, p)
    return S00, S11, S22, S01, S02, S12, energy, svm, g_tan, m_wave, det, w_min, evm
