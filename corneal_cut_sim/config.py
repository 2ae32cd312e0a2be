"""Config files at the edge: YAML -> validated library objects (SI units inside)."""
import math
import os
from dataclasses import fields
from pathlib import Path

import yaml

from corneal_cut_sim.fe.errors import FEInputError
from corneal_cut_sim.fe.material import CorneaMaterial



def config_dir():
    """The bundled config/: next to the package in a source or editable install, else
    <prefix>/share/corneal_cut_sim/config of a colcon / pip install (found by walking up from
    this file and along AMENT_PREFIX_PATH; no ROS import)."""
    pkg = Path(__file__).resolve().parent
    here = pkg.parent / "config"
    if here.is_dir():
        return here
    prefixes = list(pkg.parents) + [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for prefix in prefixes:
        cand = prefix / "share" / "corneal_cut_sim" / "config"
        if cand.is_dir():
            return cand
    return here


def _checked_values(cls, data, where):
    """Validate a mapping against the fields of dataclass cls: known keys, numbers or strings."""
    if not isinstance(data, dict):
        raise FEInputError(f"{where} must be a mapping of key: value")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise FEInputError(f"unknown key(s) {unknown} in {where}; known: {sorted(known)}")
    values = {}
    for key, value in data.items():
        if key == "equivalent_strain":
            if not isinstance(value, str):
                raise FEInputError(f"{key} in {where} must be a string, got {value!r}")
        elif isinstance(value, bool) and known[key].type in (bool, "bool"):
            pass
        elif isinstance(value, bool) or not isinstance(value, (int, float)):
            raise FEInputError(f"{key} in {where} must be a number in SI units, got {value!r}")
        else:
            value = float(value)
            if math.isnan(value):
                raise FEInputError(f"{key} in {where} is NaN")
        values[key] = value
    return values


def _read_yaml(path, what):
    try:
        return yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise FEInputError(f"cannot read {what} {path}: {exc}") from exc


def load_insertion_config(path=None, **overrides):
    """InsertionConfig from an optional YAML file (scalar keys of InsertionConfig plus the
    mappings material, geometry, keratome) and keyword overrides (SI units)."""
    from corneal_cut_sim.scenario.eye_mesh import EyeGeometry
    from corneal_cut_sim.scenario.insertion import InsertionConfig
    from corneal_cut_sim.scenario.keratome import Keratome
    data = _read_yaml(path, "scenario config") if path is not None else {}
    if not isinstance(data, dict):
        raise FEInputError(f"scenario config {path} must be a mapping of key: value, "
                           f"got a {type(data).__name__}")
    data = dict(data)
    nested = {"material": CorneaMaterial, "geometry": EyeGeometry, "keratome": Keratome}
    kwargs = {}
    from corneal_cut_sim.scenario.insertion import PROVISIONAL_FAILURE_STRESS_PA
    material_data = dict(_read_yaml(config_dir() / "cornea_material.yaml", "material config"))
    # the strengths fitted by `calibrate` (config/calibration.yaml), where the material file
    # leaves them open (A = .inf, sigma_c = 0); A falls back to the provisional value
    from corneal_cut_sim.calibration import calibrated_strengths
    fitted = calibrated_strengths()
    if not math.isfinite(float(material_data.get("failure_stress_pa", math.inf))):
        material_data["failure_stress_pa"] = fitted.get("failure_stress_pa",
                                                        PROVISIONAL_FAILURE_STRESS_PA)
    if not material_data.get("cutting_stress_pa") and "cutting_stress_pa" in fitted:
        material_data["cutting_stress_pa"] = fitted["cutting_stress_pa"]
    if "material" in data:
        sub = data.pop("material") or {}
        if not isinstance(sub, dict):
            raise FEInputError(f"scenario config {path}: material must be a mapping of key: "
                               f"value, got {sub!r}")
        material_data.update(sub)
    for key, cls in nested.items():
        sub = material_data if key == "material" else data.pop(key, None)
        if sub is not None:
            kwargs[key] = cls(**_checked_values(cls, sub, f"{path or 'defaults'}: {key}"))
    if "mesh" in data and not isinstance(data["mesh"], str):
        raise FEInputError(f"mesh in {path} must be a preset name")
    mesh = data.pop("mesh", None)
    kwargs.update(_checked_values(InsertionConfig, data, f"scenario config {path}"))
    if mesh is not None:
        kwargs["mesh"] = mesh
    kwargs.update(overrides)
    if "half" in kwargs:
        kwargs["half"] = bool(kwargs["half"])
    return InsertionConfig(**kwargs)


def load_material(path=None):
    """CorneaMaterial from a YAML mapping (default: config/cornea_material.yaml).

    Unknown keys, values of the wrong type and invalid constants raise FEInputError naming the key.
    """
    path = Path(path) if path is not None else config_dir() / "cornea_material.yaml"
    data = _read_yaml(path, "material config")
    return CorneaMaterial(**_checked_values(CorneaMaterial, data, f"material config {path}"))
