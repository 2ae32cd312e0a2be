"""The paper's reported values (config/paper_targets.yaml), in SI, for reference marks on figures
and for comparisons. Only numbers the paper's text states; nothing is interpolated here."""
import functools
import math
from pathlib import Path

import yaml

from corneal_cut_sim.config import config_dir
from corneal_cut_sim.errors import ConfigError
from corneal_cut_sim.units import PA_PER_MMHG, mm_s_to_m_s, mmhg_to_pa

#: conditions closer than this to a stated one count as that one
VELOCITY_TOL_M_S = 0.02e-3
IOP_TOL_PA = 0.1 * PA_PER_MMHG


class PaperTargetsError(ConfigError):
    """config/paper_targets.yaml is missing or malformed."""


@functools.lru_cache(maxsize=4)
def load_paper_targets(path=None):
    """{'full_width_m', 'r_insertion_m', 'drop_fraction': {v m/s: f}, 'cutting_force_n':
    {(v m/s, iop Pa): N}, 'peak_ratio_18_over_15_at_2mm_s', 'velocity_increase_1_to_2', 'source'} from the YAML file
    (default: the bundled config/paper_targets.yaml)."""
    path = Path(path) if path is not None else config_dir() / "paper_targets.yaml"
    try:
        raw = yaml.safe_load(path.read_text())
        drop = {_v(k): float(f) for k, f in raw["drop_after_peak_fraction"].items()}
        cutting = {(_v(kv), _p(kp)): float(f) for kv, per in raw["cutting_force_n"].items()
                   for kp, f in per.items()}
        return {"source": str(raw.get("source", path)),
                "full_width_m": float(raw["keratome_full_width_m"]),
                "r_insertion_m": float(raw["insertion_at_full_width_m"]),
                "drop_fraction": drop, "cutting_force_n": cutting,
                "peak_ratio_18_over_15_at_2mm_s": float(raw["peak_force_ratio_18_over_15_at_v2"]),
                "velocity_increase_1_to_2": float(raw["velocity_increase_1_to_2_fraction"])}
    except OSError as exc:
        raise PaperTargetsError(f"cannot read the paper targets {path}: {exc}") from exc
    except (yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise PaperTargetsError(f"malformed paper targets {path}: {exc!r}") from exc


def _v(key):  # 'v2_mm_s' -> 2e-3 m/s
    return mm_s_to_m_s(key[1:].split("_")[0])


def _p(key):  # 'iop15' -> Pa
    return mmhg_to_pa(key[3:])


def paper_reference(velocity_m_s, iop_pa, targets=None):
    """Reference marks for one condition: {'full_width_at_m'} always; 'drop_fraction' if the
    paper states one at this velocity; 'plateau_n' if it states the cutting force at this
    (velocity, IOP); 'plateau_range_n' = (F at 15, F at 18 mmHg) at this velocity otherwise."""
    t = targets or load_paper_targets()
    ref = {"full_width_at_m": t["r_insertion_m"]}
    vs = [v for v in t["drop_fraction"] if abs(v - velocity_m_s) <= VELOCITY_TOL_M_S]
    if vs:
        ref["drop_fraction"] = t["drop_fraction"][vs[0]]
    at_v = sorted((p, f) for (v, p), f in t["cutting_force_n"].items()
                  if abs(v - velocity_m_s) <= VELOCITY_TOL_M_S)
    exact = [f for p, f in at_v if abs(p - iop_pa) <= IOP_TOL_PA]
    if exact:
        ref["plateau_n"] = exact[0]
    elif len(at_v) >= 2:
        ref["plateau_range_n"] = (at_v[0][1], at_v[-1][1])
        ref["plateau_range_iop_pa"] = (at_v[0][0], at_v[-1][0])
    return ref


def stated_cutting_forces(velocity_m_s, targets=None):
    """[(iop Pa, N)] the paper states at this velocity (may be empty)."""
    t = targets or load_paper_targets()
    return sorted((p, f) for (v, p), f in t["cutting_force_n"].items()
                  if math.isclose(v, velocity_m_s, abs_tol=VELOCITY_TOL_M_S))
