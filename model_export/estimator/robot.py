"""The robot a dataset or a model card was made for, and its switch in the model's units.

A dataset's meta and a card hold the same two entries: "params" (beta, c_zeta, c_phi: the
non-dimensional physics the network learned) and "robot" (the robot file's name, L, g and its
switch in seconds). A card from before robot files has no "robot" entry: it was made for the
default robot's scales (L = 1 m, g = 9.81) and the typical switch.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from typing import Any

from slipsense.hil_sim.slip.robotfile import Robot, RobotFile, Sensor
from slipsense.model_export.estimator.dataset import SensorSpec

_SWITCH_KEYS = ("noise_std_s", "bias_td_s", "bias_lo_s", "quantum_s")


def robot_entry(rf: RobotFile) -> dict[str, Any]:
    """The "robot" entry of a dataset's meta or a card."""
    sw = rf.switch
    return {"name": rf.name, "leg_length_m": rf.robot.leg_length_m,
            "gravity": rf.robot.gravity, "hash": f"0x{rf.robot.robot_hash():04X}",
            "switch": {k: getattr(sw, k) for k in _SWITCH_KEYS}}


def robot_of(doc: dict[str, Any]) -> RobotFile:
    """The robot of a dataset's meta or a card (see the module's docstring)."""
    params = doc.get("params") or {}
    base = Robot()
    robot = replace(base, **{k: float(params[k]) for k in ("beta", "c_zeta", "c_phi")
                             if k in params})
    entry = doc.get("robot")
    if not isinstance(entry, dict):
        return RobotFile(name="default", robot=robot, sensor=None)
    robot = replace(robot, leg_length_m=float(entry.get("leg_length_m", base.leg_length_m)),
                    gravity=float(entry.get("gravity", base.gravity)))
    sw = entry.get("switch")
    sensor = Sensor(**{k: float(sw[k]) for k in _SWITCH_KEYS}) if isinstance(sw, dict) else None
    return RobotFile(name=str(entry.get("name", "robot")), robot=robot, sensor=sensor)


def sensor_spec(sensor: Sensor, robot: Robot) -> SensorSpec:
    """A switch in seconds as the estimator's error model, in the robot's time unit."""
    return SensorSpec(**sensor.non_dimensional(robot.units()))


def typical_of(rf: RobotFile) -> SensorSpec:
    """The switch a model is reported against: the robot file's, else the typical one, in the
    robot's time unit (a 0.3 ms bias is more of a 0.8 m leg's stride than of a 1 m leg's)."""
    return sensor_spec(rf.switch, rf.robot)


def same_physics(a: Robot, b: Robot) -> bool:
    """Whether a network made for a serves b: the same non-dimensional physics (L and g only
    scale the units, which the export takes)."""
    return (a.beta, a.c_zeta, a.c_phi) == (b.beta, b.c_zeta, b.c_phi)


def params_dict(robot: Robot) -> dict[str, float]:
    return asdict(robot.params())
