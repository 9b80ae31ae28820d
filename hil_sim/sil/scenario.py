"""SIL scenario files (TOML): the robot, where it starts, what it aims for, how it is sensed.

Physics quantities are non-dimensional like everywhere in hil_sim (speeds / sqrt(g*L), heights / L);
what a real robot would state in SI says so in its key: ``leg_length_m``, ``*_s``, ``*_m``. Unknown
tables or keys are errors, so a typo never silently falls back to a default.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from slipsense.hil_sim.slip.controller import SETPOINT, TEST_POINT
from slipsense.hil_sim.slip.model import SlipParams
from slipsense.hil_sim.slip.robotfile import (
    Robot,
    Sensor,
    parse_leg,
    parse_robot,
    parse_sensor,
)
from slipsense.hil_sim.slip.tomlfile import (
    SettingsError,
    choice,
    fail,
    integer,
    number,
    read_toml,
    top_level,
)
from slipsense.hil_sim.slip.tomlfile import table as _table

SCENARIO_DIR = Path(__file__).with_name("scenarios")
DEFAULT_SCENARIO = SCENARIO_DIR / "default.toml"

MODES = ("estimate", "truth")
CLOCKS = ("lockstep", "realtime")
TERRAINS = ("flat", "steps", "random")


ScenarioError = SettingsError  # a scenario that cannot be used: names the file and the key

__all__ = ["Robot", "Scenario", "ScenarioError", "Sensor"]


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


# Below this the filter's process noise would vanish against rounding: it would trust its stride
# map without limit.
MIN_PROCESS_STD = 1e-6


@dataclass(frozen=True)
class StrideFilterSettings:
    """The controller's stride filter (hil_sim.slip.stride_filter): what the stride map gets wrong
    per stride, non-dimensional, in each of x' and y."""

    process_std: float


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
    # None: the controller acts on the node's own prediction
    stride_filter: StrideFilterSettings | None = None
    # Convergence: the true apex within this distance (units of the state) of the set-point and
    # staying there until the end.
    tolerance: float = 0.02
    # The simulated leg where it is not the robot file's ([true_leg]; None: the file's): the
    # controller and the node's model still believe the robot file, as on a leg identified wrong.
    true_leg: SlipParams | None = None


APEX_MAX = (10.0, 20.0)  # non-dimensional x', y: far beyond any gait


def _apex(path: Path, raw: dict[str, Any], name: str) -> Apex:
    if name not in raw:  # the paper's test point and the examples' set-point
        xd, yd = TEST_POINT if name == "start" else SETPOINT
        return Apex(xd, yd)
    t = _table(path, raw, name, Apex)
    for key in ("xdot", "y"):
        if key not in t:
            raise fail(path, f"{name}.{key}", "missing")
    return Apex(number(path, f"{name}.xdot", t["xdot"], lo=0.0, hi=APEX_MAX[0], lo_open=True),
                number(path, f"{name}.y", t["y"], lo=0.0, hi=APEX_MAX[1], lo_open=True))


def _terrain(path: Path, raw: dict[str, Any]) -> Terrain:
    t = _table(path, raw, "terrain", Terrain)
    kind = choice(path, "terrain.kind", t.get("kind", "flat"), TERRAINS)
    heights = t.get("heights", [])
    if not isinstance(heights, list):
        raise fail(path, "terrain.heights", "must be a list of numbers")
    hs = tuple(number(path, f"terrain.heights[{k}]", h, lo=-0.5, hi=0.5)
               for k, h in enumerate(heights))
    if kind == "steps" and not hs:
        raise fail(path, "terrain.heights", "kind = 'steps' needs at least one height")
    return Terrain(kind=kind, heights=hs,
                   std=number(path, "terrain.std", t.get("std", 0.0), lo=0.0, hi=0.2),
                   seed=integer(path, "terrain.seed", t.get("seed", 0), 0, 2**63 - 1))


def _clock(path: Path, raw: dict[str, Any]) -> Clock:
    t = _table(path, raw, "clock", Clock)
    return Clock(
        start_s=number(path, "clock.start_s", t.get("start_s", 1.0), lo=0.0, hi=4294.0),
        tick_s=number(path, "clock.tick_s", t.get("tick_s", 0.1), lo=0.001, hi=1.0),
    )


def _link(path: Path, raw: dict[str, Any]) -> Link:
    t = _table(path, raw, "link", Link)
    d = Link()

    def prob(key: str) -> float:
        return number(path, f"link.{key}", t.get(key, 0.0), lo=0.0, hi=0.2)

    return Link(
        response_timeout_s=number(path, "link.response_timeout_s",
                                   t.get("response_timeout_s", d.response_timeout_s),
                                   lo=0.01, hi=10.0),
        node_lost_s=number(path, "link.node_lost_s", t.get("node_lost_s", d.node_lost_s),
                            lo=0.05, hi=10.0),
        drop=prob("drop"), duplicate=prob("duplicate"), reorder=prob("reorder"),
        seed=integer(path, "link.seed", t.get("seed", 0), 0, 2**63 - 1),
    )


def _stride_filter(path: Path, raw: dict[str, Any]) -> StrideFilterSettings | None:
    if "filter" not in raw:
        return None
    t = _table(path, raw, "filter", StrideFilterSettings)
    if "process_std" not in t:
        raise fail(path, "filter.process_std", "missing")
    std = number(path, "filter.process_std", t["process_std"], lo=0.0, hi=1.0)
    if std == 0:
        return None
    if std < MIN_PROCESS_STD:
        raise fail(path, "filter.process_std",
                   f"must be 0 (off) or >= {MIN_PROCESS_STD:g}, got {std!r}")
    return StrideFilterSettings(std)


_TOP_KEYS = {"name", "strides", "mode", "clock_mode", "tolerance", "robot", "start", "setpoint",
             "terrain", "sensor", "clock", "link", "filter", "true_leg"}


def _true_leg(path: Path, raw: dict[str, Any], robot: Robot) -> SlipParams | None:
    if "true_leg" not in raw:
        return None
    return parse_leg(path, "true_leg", _table(path, raw, "true_leg", SlipParams), robot.params())


def parse_scenario(raw: dict[str, Any], path: Path) -> Scenario:
    """Validate a parsed TOML document; ScenarioError names the file and the key."""
    name = top_level(path, raw, _TOP_KEYS)
    if "strides" not in raw:
        raise fail(path, "strides", "missing")
    robot = parse_robot(path, raw)
    return Scenario(
        name=name,
        strides=integer(path, "strides", raw["strides"], 2, 1_000_000),
        start=_apex(path, raw, "start"),
        setpoint=_apex(path, raw, "setpoint"),
        mode=choice(path, "mode", raw.get("mode", "estimate"), MODES),
        clock_mode=choice(path, "clock_mode", raw.get("clock_mode", "lockstep"), CLOCKS),
        robot=robot,
        true_leg=_true_leg(path, raw, robot),
        terrain=_terrain(path, raw),
        sensor=parse_sensor(path, raw),
        clock=_clock(path, raw),
        link=_link(path, raw),
        stride_filter=_stride_filter(path, raw),
        tolerance=number(path, "tolerance", raw.get("tolerance", 0.02), lo=0.0, lo_open=True,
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
    raw = read_toml(p)
    base_name = raw.pop("based_on", None)
    if base_name is None:
        return raw
    if not isinstance(base_name, str) or not base_name:
        raise fail(p, "based_on", f"must be a scenario name or file, got {base_name!r}")
    if depth >= MAX_BASE_DEPTH:
        raise fail(p, "based_on", f"more than {MAX_BASE_DEPTH} levels (a loop?)")
    shipped = SCENARIO_DIR / f"{base_name}.toml"
    base_path = shipped if shipped.is_file() and "/" not in base_name else p.parent / base_name
    if not base_path.is_file():
        raise fail(p, "based_on", f"no scenario {base_name!r} (shipped: "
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

