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


def load_material(path=None):
    """CorneaMaterial from a YAML mapping (default: config/cornea_material.yaml).

    Unknown keys, values of the wrong type and invalid constants raise FEInputError naming the key.
    """
    path = Path(path) if path is not None else config_dir() / "cornea_material.yaml"
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise FEInputError(f"cannot read material config {path}: {exc}") from exc
    if not isinstance(data, dict):
        raise FEInputError(f"material config {path} must be a mapping of key: value")
    known = {f.name: f for f in fields(CorneaMaterial)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise FEInputError(f"unknown key(s) {unknown} in {path}; known: {sorted(known)}")
    values = {}
    for key, value in data.items():
        if key == "equivalent_strain":
            if not isinstance(value, str):
                raise FEInputError(f"{key} in {path} must be a string, got {value!r}")
        elif isinstance(value, bool) or not isinstance(value, (int, float)):
            raise FEInputError(f"{key} in {path} must be a number in SI units, got {value!r}")
        else:
            value = float(value)
            if math.isnan(value):
                raise FEInputError(f"{key} in {path} is NaN")
        values[key] = value
    return CorneaMaterial(**values)
