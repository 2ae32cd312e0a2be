"""The fitted IOP law: the strengths of the cut at an IOP (empirical, labelled as such).

The model's own IOP effect on the force is small (membrane pre-stress and stiffening; measured
in docs/model.md), far below the paper's. Where the data exceed the physics, the cutting
toughness G_c and the failure stress A follow (P / P0)^k, with P0 and the exponents k fields of
:class:`~corneal_cut_sim.fe.material.CorneaMaterial` (fitted by ``calibrate``, set in
config/calibration.yaml). An exponent of 0 is no law; :data:`PHYSICAL_ONLY` switches both off.
:func:`material_at_iop` is applied once, where the session builds its model: the FE core sees
plain strengths.
"""
from dataclasses import replace

from corneal_cut_sim.fe.errors import FEInputError

#: overrides (dotted InsertionConfig fields) that switch the fitted law off: the physics only
PHYSICAL_ONLY = {"material.iop_exponent_toughness": 0.0, "material.iop_exponent_strength": 0.0}


def has_iop_law(material):
    """True if either exponent of the fitted IOP law is set."""
    return bool(material.iop_exponent_toughness or material.iop_exponent_strength)


def iop_factors(material, iop_pa):
    """(G_c factor, A factor) (-) of the fitted law at iop_pa (Pa): (P / P0)^k each, 1.0 for a
    zero exponent. FEInputError for IOP <= 0 under a law (the power law is not defined there)."""
    if not has_iop_law(material):
        return 1.0, 1.0
    if not iop_pa > 0:
        raise FEInputError(f"the fitted IOP law (P / P0)^k needs an IOP > 0, got {iop_pa!r} Pa; "
                           "set its exponents to 0 for the physics only")
    ratio = iop_pa / material.iop_reference_pa
    return ratio ** material.iop_exponent_toughness, ratio ** material.iop_exponent_strength


def material_at_iop(material, iop_pa):
    """The material the model is built with at iop_pa (Pa): G_c and A scaled by
    :func:`iop_factors`, the law then cleared (applying it again changes nothing)."""
    if not has_iop_law(material):
        return material
    f_g, f_a = iop_factors(material, iop_pa)
    return replace(material, cutting_toughness_j_m2=material.cutting_toughness_j_m2 * f_g,
                   failure_stress_pa=material.failure_stress_pa * f_a,
                   iop_exponent_toughness=0.0, iop_exponent_strength=0.0)


def iop_law_words(material):
    """'IOP law (P / 1999.8 Pa)^k, k_G = 1.5, k_A = -0.3' or 'no IOP law (physics only)'."""
    if not has_iop_law(material):
        return "no IOP law (physics only)"
    return (f"fitted IOP law (P / {material.iop_reference_pa:.5g} Pa)^k, k_G = "
            f"{material.iop_exponent_toughness:.4g}, k_A = {material.iop_exponent_strength:.4g}")
