"""The cutting-speed law: a cutting toughness that depends on the blade speed,
G_c(v) = G_c (v / v0)^m (m = material.toughness_rate_exponent, v0 =
material.toughness_reference_speed_m_s). m = 0 is no law (rate-independent cutting).

Applied, like the IOP law, once where the session builds its model, at the run's constant
blade speed (InsertionConfig.velocity_m_s): the FE core then sees a plain G_c, and the work the
edges do per unit area of cut is G_c(v) (fe.model's cut law).
"""
from dataclasses import replace

from corneal_cut_sim.fe.errors import FEInputError


def toughness_factor(material, speed_m_s):
    """(v / v0)^m (-) for a blade speed v = speed_m_s (m/s); 1.0 when m = 0."""
    m = material.toughness_rate_exponent
    if m == 0.0:
        return 1.0
    if not speed_m_s > 0:
        raise FEInputError(f"the cutting-speed law needs a blade speed > 0, got {speed_m_s!r} m/s")
    return (speed_m_s / material.toughness_reference_speed_m_s) ** m


def material_at_speed(material, speed_m_s):
    """The material with G_c scaled by :func:`toughness_factor` and the law cleared (applying
    it again changes nothing)."""
    if material.toughness_rate_exponent == 0.0:
        return material
    return replace(material, cutting_toughness_j_m2=material.cutting_toughness_j_m2
                   * toughness_factor(material, speed_m_s), toughness_rate_exponent=0.0)
