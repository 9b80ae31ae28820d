"""SIL scenario files (TOML): the robot, where it starts, what it aims for, how it is sensed.

Physics quantities are non-dimensional like everywhere in hil_sim (speeds / sqrt(g*L), heights / L);
what a real robot would state in SI says so in its key: ``leg_length_m``, ``*_s``, ``*_m``. Unknown
tables or keys are errors, so a typo never silently falls back to a default.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from slipsense.hil_sim.slip.controller import SETPOINT, TEST_POINT
from slipsense.hil_sim.slip.model import SlipParams
from slipsense.hil_sim.slip.units import G_STANDARD

SCENARIO_DIR = Path(__file__).with_name("scenarios")
DEFAULT_SCENARIO = SCENARIO_DIR / "default.toml"

MODES = ("estimate", "truth")
CLOCKS = ("lockstep", "realtime")
TERRAINS = ("flat", "steps", "random")


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names the file and the key."""


_SLIP = SlipParams()


@dataclass(frozen=True)
class Robot:
    """The simulated robot; defaults: hil_sim.slip.model.SlipParams() and a 1 m leg."""

    leg_length_m: float = 1.0
    gravity: float = G_STANDARD
    beta: float = _SLIP.beta
    c_zeta: float = _SLIP.c_zeta
    c_phi: float = _SLIP.c_phi


@dataclass(frozen=True)
class Apex:
    xdot: float
    y: float


@dataclass(frozen=True)
class Terrain:
    kind: str = "flat"
    heights: tuple[float, ...] = ()  # steps: ground height under touchdown i (repeats), units of L
    std: float = 0.0  # random: standard deviation of the ground height, units of L
    seed: int = 0


@dataclass(frozen=True)
class Sensor:
    """The foot switch, in seconds (slipsense.hil_sim.slip.sensor.SensorModel after conversion)."""

    noise_std_s: float = 0.0
    bias_td_s: float = 0.0
    bias_lo_s: float = 0.0
    quantum_s: float = 0.0
    seed: int = 1


@dataclass(frozen=True)
class Clock:
    start_s: float = 1.0  # sim time of the first apex; 32-bit microsecond times wrap at 4294.97 s
    tick_s: float = 0.1  # lockstep SIM_CLOCK period (drives the node's 10 Hz heartbeat)


@dataclass(frozen=True)
class Link:
    """How long the robot waits for the node, in wall seconds, and faults on what it receives."""

    response_timeout_s: float = 0.3  # for the estimate frames after a liftoff
    node_lost_s: float = 0.6  # silence after which the node is reported lost
    drop: float = 0.0  # probability a node frame is dropped before the robot sees it
    duplicate: float = 0.0
    reorder: float = 0.0  # ... swapped with the next frame of the same identifier
    seed: int = 0


@dataclass(frozen=True)
class Scenario:
    name: str
    strides: int
    start: Apex
    setpoint: Apex
    mode: str = "estimate"
    clock_mode: str = "lockstep"
    robot: Robot = field(default_factory=Robot)
    terrain: Terrain = field(default_factory=Terrain)
    sensor: Sensor = field(default_factory=Sensor)
    clock: Clock = field(default_factory=Clock)
    link: Link = field(default_factory=Link)
    # Convergence: the true apex within this distance (units of the state) of the set-point and
    # staying there until the end.
    tolerance: float = 0.02


def _fail(path: Path, key: str, why: str) -> ScenarioError:
    return ScenarioError(f"{path}: {key}: {why}")


# Documented bounds (docs/sil.md): what the bus can carry and the SLIP model can mean.
MAX_LEG_LENGTH_M = 6.5
GRAVITY_RANGE = (0.1, 100.0)  # m/s^2: from a small asteroid's pull to ten times the Earth's
APEX_MAX = (10.0, 20.0)  # non-dimensional x', y: far beyond any gait


def _number(path: Path, key: str, value: Any, *, lo: float = -math.inf, hi: float = math.inf,
            lo_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _fail(path, key, f"must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v < lo or v > hi or (lo_open and v == lo):
        lo_txt = f"> {lo:g}" if lo_open else f">= {lo:g}"
        raise _fail(path, key, f"must be finite, {lo_txt} and <= {hi:g}, got {value!r}")
    return v


def _integer(path: Path, key: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise _fail(path, key, f"must be an integer in {lo}..{hi}, got {value!r}")
    return value


def _choice(path: Path, key: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise _fail(path, key, f"must be one of {', '.join(choices)}, got {value!r}")
    return value


def _table(path: Path, raw: dict[str, Any], name: str, cls: type) -> dict[str, Any]:
    """The table's items, after checking that every key is a field of cls."""
    table = raw.get(name, {})
    if not isinstance(table, dict):
        raise _fail(path, name, "must be a table ([" + name + "])")
    known = {f.name for f in fields(cls)}
    for key in table:
        if key not in known:
            raise _fail(path, f"{name}.{key}", f"unknown key (known: {', '.join(sorted(known))})")
    return table


def _robot(path: Path, raw: dict[str, Any]) -> Robot:
    t = _table(path, raw, "robot", Robot)
    d = Robot()
    return Robot(
        # LEG_COMMAND.LegLengthTd carries up to 6.5535 m; keep clear of its last raw step
        leg_length_m=_number(path, "robot.leg_length_m", t.get("leg_length_m", d.leg_length_m),
                             lo=0.0, hi=MAX_LEG_LENGTH_M, lo_open=True),
        gravity=_number(path, "robot.gravity", t.get("gravity", d.gravity), lo=GRAVITY_RANGE[0],
                        hi=GRAVITY_RANGE[1]),
        beta=_number(path, "robot.beta", t.get("beta", d.beta), lo=0.0, lo_open=True),
        c_zeta=_number(path, "robot.c_zeta", t.get("c_zeta", d.c_zeta), lo=0.0),
        c_phi=_number(path, "robot.c_phi", t.get("c_phi", d.c_phi), lo=0.0),
    )


def _apex(path: Path, raw: dict[str, Any], name: str) -> Apex:
    if name not in raw:  # the paper's test point and the examples' set-point
        xd, yd = TEST_POINT if name == "start" else SETPOINT
        return Apex(xd, yd)
    t = _table(path, raw, name, Apex)
    for key in ("xdot", "y"):
        if key not in t:
            raise _fail(path, f"{name}.{key}", "missing")
    return Apex(_number(path, f"{name}.xdot", t["xdot"], lo=0.0, hi=APEX_MAX[0], lo_open=True),
                _number(path, f"{name}.y", t["y"], lo=0.0, hi=APEX_MAX[1], lo_open=True))


def _terrain(path: Path, raw: dict[str, Any]) -> Terrain:
    t = _table(path, raw, "terrain", Terrain)
    kind = _choice(path, "terrain.kind", t.get("kind", "flat"), TERRAINS)
    heights = t.get("heights", [])
    if not isinstance(heights, list):
        raise _fail(path, "terrain.heights", "must be a list of numbers")
    hs = tuple(_number(path, f"terrain.heights[{k}]", h, lo=-0.5, hi=0.5)
               for k, h in enumerate(heights))
    if kind == "steps" and not hs:
        raise _fail(path, "terrain.heights", "kind = 'steps' needs at least one height")
    return Terrain(kind=kind, heights=hs,
                   std=_number(path, "terrain.std", t.get("std", 0.0), lo=0.0, hi=0.2),
                   seed=_integer(path, "terrain.seed", t.get("seed", 0), 0, 2**63 - 1))


def _sensor(path: Path, raw: dict[str, Any]) -> Sensor:
    t = _table(path, raw, "sensor", Sensor)
    return Sensor(
        noise_std_s=_number(path, "sensor.noise_std_s", t.get("noise_std_s", 0.0), lo=0.0, hi=0.1),
        bias_td_s=_number(path, "sensor.bias_td_s", t.get("bias_td_s", 0.0), lo=-0.1, hi=0.1),
        bias_lo_s=_number(path, "sensor.bias_lo_s", t.get("bias_lo_s", 0.0), lo=-0.1, hi=0.1),
        quantum_s=_number(path, "sensor.quantum_s", t.get("quantum_s", 0.0), lo=0.0, hi=0.1),
        seed=_integer(path, "sensor.seed", t.get("seed", 1), 0, 2**63 - 1),
    )


def _clock(path: Path, raw: dict[str, Any]) -> Clock:
    t = _table(path, raw, "clock", Clock)
    return Clock(
        start_s=_number(path, "clock.start_s", t.get("start_s", 1.0), lo=0.0, hi=4294.0),
        tick_s=_number(path, "clock.tick_s", t.get("tick_s", 0.1), lo=0.001, hi=1.0),
    )


def _link(path: Path, raw: dict[str, Any]) -> Link:
    t = _table(path, raw, "link", Link)
    d = Link()

    def prob(key: str) -> float:
        return _number(path, f"link.{key}", t.get(key, 0.0), lo=0.0, hi=0.2)

    return Link(
        response_timeout_s=_number(path, "link.response_timeout_s",
                                   t.get("response_timeout_s", d.response_timeout_s),
                                   lo=0.01, hi=10.0),
        node_lost_s=_number(path, "link.node_lost_s", t.get("node_lost_s", d.node_lost_s),
                            lo=0.05, hi=10.0),
        drop=prob("drop"), duplicate=prob("duplicate"), reorder=prob("reorder"),
        seed=_integer(path, "link.seed", t.get("seed", 0), 0, 2**63 - 1),
    )


_TOP_KEYS = {"name", "strides", "mode", "clock_mode", "tolerance", "robot", "start", "setpoint",
             "terrain", "sensor", "clock", "link"}


def parse_scenario(raw: dict[str, Any], path: Path) -> Scenario:
    """Validate a parsed TOML document; ScenarioError names the file and the key."""
    for key in raw:
        if key not in _TOP_KEYS:
            raise _fail(path, key, f"unknown key (known: {', '.join(sorted(_TOP_KEYS))})")
    name = raw.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise _fail(path, "name", f"must be a non-empty string, got {name!r}")
    if "strides" not in raw:
        raise _fail(path, "strides", "missing")
    return Scenario(
        name=name,
        strides=_integer(path, "strides", raw["strides"], 2, 1_000_000),
        start=_apex(path, raw, "start"),
        setpoint=_apex(path, raw, "setpoint"),
        mode=_choice(path, "mode", raw.get("mode", "estimate"), MODES),
        clock_mode=_choice(path, "clock_mode", raw.get("clock_mode", "lockstep"), CLOCKS),
        robot=_robot(path, raw),
        terrain=_terrain(path, raw),
        sensor=_sensor(path, raw),
        clock=_clock(path, raw),
        link=_link(path, raw),
        tolerance=_number(path, "tolerance", raw.get("tolerance", 0.02), lo=0.0, lo_open=True,
                          hi=1.0),
    )


def load_scenario(path: Path | str) -> Scenario:
    """Read and validate a scenario file (TOML syntax errors keep tomllib's line and column).

    A file with ``based_on = "NAME"`` (a shipped scenario) or ``based_on = "other.toml"`` (beside
    it) holds only what differs from that scenario: its tables are merged key by key over the
    base's ([terrain] replaces the base's whole)."""
    p = Path(path)
    return parse_scenario(_load_raw(p, depth=0), p)


MAX_BASE_DEPTH = 4
_REPLACED_TABLES = ("terrain",)  # one terrain is one thing: no key-by-key merge


def _load_raw(p: Path, depth: int) -> dict[str, Any]:
    raw = _read_toml(p)
    base_name = raw.pop("based_on", None)
    if base_name is None:
        return raw
    if not isinstance(base_name, str) or not base_name:
        raise _fail(p, "based_on", f"must be a scenario name or file, got {base_name!r}")
    if depth >= MAX_BASE_DEPTH:
        raise _fail(p, "based_on", f"more than {MAX_BASE_DEPTH} levels (a loop?)")
    shipped = SCENARIO_DIR / f"{base_name}.toml"
    base_path = shipped if shipped.is_file() and "/" not in base_name else p.parent / base_name
    if not base_path.is_file():
        raise _fail(p, "based_on", f"no scenario {base_name!r} (shipped: "
                    f"{', '.join(sorted(q.stem for q in SCENARIO_DIR.glob('*.toml')))})")
    merged = _load_raw(base_path, depth + 1)
    merged.pop("name", None)  # a scenario's name is its own
    for key, value in raw.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict) \
                and key not in _REPLACED_TABLES:
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    return merged


def _read_toml(p: Path) -> dict[str, Any]:
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        line = p.read_bytes()[: exc.start].count(b"\n") + 1
        raise ScenarioError(f"{p}: line {line}: not UTF-8 text") from None
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read: {exc.strerror or exc}") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{p}: arrays or tables nest too deep to be a scenario") from None
    return raw
