"""Which node a SIL run needs, and whether the node on the bus is it.

The node says what it runs (its ready line, and NODE_IDENTITY on the bus): the model id and the
hash of the robot the model was exported for (hil_sim.slip.robotfile.Robot.robot_hash). A run
whose robot is not the node's, or whose `--model` is not the model the node was built with,
cannot show anything about the estimator, so it is refused before it starts.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from slipsense.hil_sim.slip.robotfile import Robot


class NodeMismatch(ValueError):
    """The node on the bus was not built for this run's robot or model."""


@dataclass(frozen=True)
class Wanted:
    """What this run needs of the node."""

    robot: Robot
    robot_label: str  # where the run's robot comes from (scenario, robot file, model card)
    model_id: int | None = None  # from --model (None: any model made for the robot)
    model_label: str = ""
    build_hint: str = "make firmware-host"  # the command that builds the right node
    known_robots: tuple[tuple[int, str], ...] = ()  # robot hashes we can name in a message


_READY = re.compile(r"model id 0x([0-9a-fA-F]+), robot hash 0x([0-9a-fA-F]+)")


def from_ready_line(line: str) -> tuple[int, int] | None:
    """(model id, robot hash) from the node's ready line, None when it names neither."""
    m = _READY.search(line)
    return (int(m.group(1), 16), int(m.group(2), 16)) if m else None


def check(wanted: Wanted, model_id: int, robot_hash: int) -> None:
    """NodeMismatch naming both sides when the node is not the one the run needs."""
    mine = wanted.robot.robot_hash()
    if robot_hash not in (0, mine):  # 0: a model of unknown robot (a test network)
        names = dict(wanted.known_robots)
        theirs = names.get(robot_hash, "a robot this run does not know")
        raise NodeMismatch(
            f"the node's model (0x{model_id:04X}) was made for robot 0x{robot_hash:04X} "
            f"({theirs}); this run's robot ({wanted.robot_label}) is 0x{mine:04X} "
            f"({wanted.robot.describe()}): run the robot the model was made for (--robot), or "
            f"build a model for this one (`slipsense build-model --robot FILE --out DIR`, then "
            f"`make firmware-host MODEL=DIR` and `slipsense sil --model DIR`)")
    if wanted.model_id is not None and model_id != wanted.model_id:
        raise NodeMismatch(
            f"the node runs model 0x{model_id:04X}, not {wanted.model_label} (0x"
            f"{wanted.model_id:04X}): the node is stale or built for another model; rebuild it "
            f"with `{wanted.build_hint}`")


def model_node(card_path: Path) -> tuple[Path | None, str]:
    """The node built for a model card, and the command that builds it: a committed model's is
    the checkout's (build/host), a model folder's is DIR/build/host."""
    from slipsense.binaries import model_build

    build, command = model_build(card_path)
    return (None if build is None else build / "slipsense_node"), command
