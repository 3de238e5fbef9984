"""Scenarios from configuration data (the parsed contents of a TOML file).

Strict: an unknown key, a wrong type or an out-of-range value raises ``ValueError`` naming
the key, the value and what is allowed. File reading is the CLI's job; this module only
turns a mapping into a :class:`~ibvt_ctrl.scenario.Scenario`.
"""
from __future__ import annotations

from dataclasses import fields, replace

from .params import CameraParams, GainParams, MotorParams, RobotParams
from .scenario import SCENARIOS, get_scenario
from .sensing import CameraConditions

__all__ = ["SCENARIO_KEYS", "scenario_from_mapping"]

#: Top-level scalar keys a scenario file may set (fields of Scenario).
SCENARIO_KEYS = ("name", "t_final", "dt", "s0_px", "sd_px", "d_reading", "w0", "tau0",
                 "steady_state_from", "fov_check")
_SECTIONS = {"camera": CameraParams, "robot": RobotParams, "motor": MotorParams,
             "gains": GainParams}
_TYPES = {"name": str, "t_final": (int, float), "dt": (int, float), "s0_px": list,
          "sd_px": list, "d_reading": str, "w0": list, "tau0": list,
          "steady_state_from": (int, float), "fov_check": bool}


def scenario_from_mapping(data: dict, source: str = "scenario file"):
    """A Scenario from a mapping such as ``tomllib.load(f)``.

    Keys: ``base`` (a named scenario, default ``"paper"``), the scalars of
    :data:`SCENARIO_KEYS`, the tables ``[camera]``, ``[robot]``, ``[motor]``, ``[gains]``
    whose keys are the fields of the matching parameter dataclass, and
    ``[camera_conditions]`` with the fields of
    :class:`~ibvt_ctrl.sensing.CameraConditions` (``occlusions = [[t0, t1], ...]``).
    """
    if not isinstance(data, dict):
        raise ValueError(f"{source}: expected a table of keys, got {type(data).__name__}")
    allowed = {"base", *SCENARIO_KEYS, *_SECTIONS, "camera_conditions"}
    for key in data:
        if key not in allowed:
            raise ValueError(f"{source}: unknown key {key!r}; allowed: {sorted(allowed)}")
    base = data.get("base", "paper")
    if base not in SCENARIOS:
        raise ValueError(f"{source}: base = {base!r} is not one of {sorted(SCENARIOS)}")
    changes = {}
    for key in SCENARIO_KEYS:
        if key in data:
            value = data[key]
            typ = _TYPES[key]
            if isinstance(value, bool) and typ is not bool:
                ok = False
            else:
                ok = isinstance(value, typ)
            if not ok:
                names = typ.__name__ if isinstance(typ, type) else " or ".join(t.__name__ for t in typ)
                raise ValueError(f"{source}: {key} = {value!r} has type {type(value).__name__}; "
                                 f"expected {names}")
            changes[key] = tuple(value) if isinstance(value, list) else value
    sc = get_scenario(base)
    params = sc.params
    for section, cls in _SECTIONS.items():
        if section not in data:
            continue
        table = data[section]
        if not isinstance(table, dict):
            raise ValueError(f"{source}: [{section}] must be a table, got {table!r}")
        names = {f.name for f in fields(cls)}
        for key in table:
            if key not in names:
                raise ValueError(f"{source}: unknown key {section}.{key}; allowed: {sorted(names)}")
        params = params.replace(**{section: replace(getattr(params, section), **table)})
    if "camera_conditions" in data:
        table = data["camera_conditions"]
        if not isinstance(table, dict):
            raise ValueError(f"{source}: [camera_conditions] must be a table, got {table!r}")
        names = {f.name for f in fields(CameraConditions)}
        for key in table:
            if key not in names:
                raise ValueError(f"{source}: unknown key camera_conditions.{key}; allowed: "
                                 f"{sorted(names)}")
        table = dict(table)
        if "occlusions" in table:
            occ = table["occlusions"]
            if not isinstance(occ, list):
                raise ValueError(f"{source}: camera_conditions.occlusions = {occ!r} must be a "
                                 f"list of [t_start, t_end] pairs")
            table["occlusions"] = tuple(tuple(iv) if isinstance(iv, list) else iv for iv in occ)
        try:
            changes["camera_conditions"] = replace(sc.camera_conditions, **table)
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None
    return sc.replace(params=params, **changes)
