"""Robot files (TOML): one robot's leg and, optionally, its foot switch.

A robot file feeds every step from data to firmware (`slipsense build-model --robot`,
`slipsense export --robot`, `slipsense sil --robot`, docs/robot.md). Keys, in SI where they say so:

    [robot]                  # every key optional; defaults: hil_sim.slip.model.SlipParams, 1 m leg
    leg_length_m = 1.0       # free leg length L, m
    gravity = 9.81           # m/s^2
    beta = 25.0              # leg stiffness k*L/(m*g), non-dimensional
    c_zeta = 0.2             # radial leg damping, non-dimensional
    c_phi = 0.02             # angular damping, non-dimensional

    [sensor]                 # optional: the foot switch; without it the typical switch
    noise_std_s = 150e-6     # white jitter per edge, s
    bias_td_s = 300e-6       # touchdown seen late by, s
    bias_lo_s = -300e-6      # liftoff seen late by (negative: early), s
    quantum_s = 1e-6         # timer tick, s
    seed = 1                 # the jitter's seed (SIL)

The model and the firmware see only the non-dimensional part (beta, c_zeta, c_phi) and the
scales L and g; `Robot.robot_hash` digests all five, so a node can say which robot it was made for.
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from slipsense.hil_sim.slip.model import SlipParams
from slipsense.hil_sim.slip.tomlfile import (
    SettingsError,
    fail,
    integer,
    number,
    read_toml,
    table,
    top_level,
)
from slipsense.hil_sim.slip.units import G_STANDARD, Units

ROBOT_DIR = Path(__file__).resolve().parents[1] / "robots"
DEFAULT_ROBOT = ROBOT_DIR / "default.toml"

# What the bus can carry and the SLIP model can mean (docs/robot.md).
MAX_LEG_LENGTH_M = 6.5  # LEG_COMMAND.LegLengthTd carries up to 6.5535 m
GRAVITY_RANGE = (0.1, 100.0)  # m/s^2: from a small asteroid's pull to ten times the Earth's

RobotFileError = SettingsError

_SLIP = SlipParams()


@dataclass(frozen=True)
class Robot:
    """A robot's leg; defaults: hil_sim.slip.model.SlipParams() and a 1 m leg."""

    leg_length_m: float = 1.0
    gravity: float = G_STANDARD
    beta: float = _SLIP.beta
    c_zeta: float = _SLIP.c_zeta
    c_phi: float = _SLIP.c_phi

    def params(self) -> SlipParams:
        return SlipParams(beta=self.beta, c_zeta=self.c_zeta, c_phi=self.c_phi)

    def units(self) -> Units:
        return Units(self.leg_length_m, self.gravity)

    def robot_hash(self) -> int:
        """16 bits of the SHA-256 of the five numbers (IEEE doubles): NODE_IDENTITY.RobotHash.
        Never 0, which the node sends for a model of unknown robot."""
        digest = hashlib.sha256(struct.pack("<5d", self.leg_length_m, self.gravity, self.beta,
                                            self.c_zeta, self.c_phi)).digest()
        return int.from_bytes(digest[:2], "little") or 1

    def describe(self) -> str:
        return (f"L = {self.leg_length_m:g} m, g = {self.gravity:g} m/s^2, beta = {self.beta:g}, "
                f"c_zeta = {self.c_zeta:g}, c_phi = {self.c_phi:g}")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class Sensor:
    """A foot switch, in seconds (hil_sim.slip.sensor.SensorModel after conversion)."""

    noise_std_s: float = 0.0
    bias_td_s: float = 0.0
    bias_lo_s: float = 0.0
    quantum_s: float = 0.0
    seed: int = 1

    def non_dimensional(self, units: Units) -> dict[str, float]:
        """noise_std, bias_td, bias_lo, quantum in the robot's time unit sqrt(L/g)."""
        t = units.time_scale
        return {"noise_std": self.noise_std_s / t, "bias_td": self.bias_td_s / t,
                "bias_lo": self.bias_lo_s / t, "quantum": self.quantum_s / t}


# The typical switch the cards report against when a robot file names none: 0.15 ms of jitter
# per edge, a force-threshold switch that closes 0.3 ms after touchdown and opens 0.3 ms before
# liftoff, a 1 MHz timer (docs/estimator.md).
TYPICAL_SWITCH = Sensor(noise_std_s=150e-6, bias_td_s=300e-6, bias_lo_s=-300e-6, quantum_s=1e-6)


@dataclass(frozen=True)
class RobotFile:
    name: str
    robot: Robot
    sensor: Sensor | None  # None: the file names no switch
    path: Path | None = None

    @property
    def switch(self) -> Sensor:
        """The file's switch, else the typical one."""
        return self.sensor if self.sensor is not None else TYPICAL_SWITCH


# the leg's non-dimensional physics (SlipParams' fields) and the range each key accepts
LEG_RANGES: dict[str, dict[str, Any]] = {
    "beta": {"lo": 0.0, "lo_open": True, "hi": 1e4},
    "c_zeta": {"lo": 0.0, "hi": 100.0},
    "c_phi": {"lo": 0.0, "hi": 100.0},
}


def parse_leg(path: Path, name: str, t: dict[str, Any], defaults: SlipParams) -> SlipParams:
    """The leg keys of table `name` (items `t`), each checked against LEG_RANGES; a key left out
    takes its value from `defaults`."""
    return SlipParams(**{k: number(path, f"{name}.{k}", t.get(k, getattr(defaults, k)), **r)
                         for k, r in LEG_RANGES.items()})


def parse_robot(path: Path, raw: dict[str, Any]) -> Robot:
    t = table(path, raw, "robot", Robot)
    d = Robot()
    leg = parse_leg(path, "robot", t, d.params())
    return Robot(
        leg_length_m=number(path, "robot.leg_length_m", t.get("leg_length_m", d.leg_length_m),
                            lo=0.0, hi=MAX_LEG_LENGTH_M, lo_open=True),
        gravity=number(path, "robot.gravity", t.get("gravity", d.gravity), lo=GRAVITY_RANGE[0],
                       hi=GRAVITY_RANGE[1]),
        beta=leg.beta, c_zeta=leg.c_zeta, c_phi=leg.c_phi,
    )


def parse_sensor(path: Path, raw: dict[str, Any]) -> Sensor:
    t = table(path, raw, "sensor", Sensor)
    return Sensor(
        noise_std_s=number(path, "sensor.noise_std_s", t.get("noise_std_s", 0.0), lo=0.0, hi=0.1),
        bias_td_s=number(path, "sensor.bias_td_s", t.get("bias_td_s", 0.0), lo=-0.1, hi=0.1),
        bias_lo_s=number(path, "sensor.bias_lo_s", t.get("bias_lo_s", 0.0), lo=-0.1, hi=0.1),
        quantum_s=number(path, "sensor.quantum_s", t.get("quantum_s", 0.0), lo=0.0, hi=0.1),
        seed=integer(path, "sensor.seed", t.get("seed", 1), 0, 2**63 - 1),
    )


_KEYS = {"name", "robot", "sensor"}


def load_robot(path: Path | str) -> RobotFile:
    """Read and validate a robot file; a bare name (no suffix, no folder) is a shipped robot
    in hil_sim/robots."""
    p = Path(path)
    if p.suffix == "" and p.parent == Path(".") and not p.exists():
        p = ROBOT_DIR / f"{p.name}.toml"
    if not p.is_file():
        shipped = ", ".join(sorted(q.stem for q in ROBOT_DIR.glob("*.toml")))
        raise SettingsError(f"{p}: no such robot file (shipped robots: {shipped})")
    raw = read_toml(p)
    name = top_level(p, raw, _KEYS)
    robot = parse_robot(p, raw)
    try:
        robot.params()
    except ValueError as exc:
        raise fail(p, "robot", str(exc)) from None
    sensor = parse_sensor(p, raw) if "sensor" in raw else None
    return RobotFile(name=name, robot=robot, sensor=sensor, path=p)


def shipped_robots() -> list[tuple[str, Robot]]:
    """(name, robot) of every readable robot file in hil_sim/robots, by name."""
    out = []
    for path in sorted(ROBOT_DIR.glob("*.toml")):
        try:
            out.append((path.stem, load_robot(path).robot))
        except SettingsError:
            continue
    return out
