"""Model files: a JSON model card plus its weights, and the loader everyone uses.

A model named NAME is two files side by side: NAME.json (the card) and NAME.npz (the weights of an
``nn.Sequential`` of Linear and ReLU layers, last layer Linear, as numpy arrays named like its
state_dict: "0.weight", "0.bias", "2.weight", ...; a torch state_dict NAME.pt is read too). The
weights load without torch, so the integer backends (reference, firmware) run where torch is not
installed; the float network (``LoadedModel.net``) is built with torch when asked for. The
network maps normalized inputs to normalized outputs:

    out = net((x - input_mean) / input_std) * output_std + output_mean

A card may carry a consistency check under "consistency": a second, small network (its weights
in NAME_check.npz) whose one output is the residual of the over-determined history inputs (the
measured value of the input named by "target" minus what the other six say it must be, or with
target "timing_bias" the switch's timing-bias sum the durations hold); where |residual| exceeds
"limit" the estimate is flagged STATUS_INCONSISTENT. A card may also carry "self_calibration":
a third network (NAME_selfcal.npz) with target "timing_bias" and the constants (window, clip,
noise) of the filter that learns the switch's timing bias (estimator.selfcal).

torch is imported inside the functions that need it, so importing this module stays cheap.
"""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from slipsense.host.protocol import status_bit
from slipsense.model_export.estimator.features import (
    CHECK_OUTPUTS,
    CHECK_TARGETS,
    HISTORY_INPUTS,
    OUTPUTS,
    check_inputs,
)

if TYPE_CHECKING:
    import torch

CARD_VERSION = 1
# How far (non-dimensional) an apex estimate may lie outside the card's ranges.state before the
# status says STATUS_OUT_OF_REGION: the network was never taught there.
STATE_MARGIN = 0.02
MODELS_DIR = Path(__file__).resolve().parents[1] / "models"  # the committed models
DEFAULT_MODEL = "default"

# Keys every card must have, and the vector keys whose length must match inputs / outputs.
REQUIRED_KEYS = (
    "name",
    "version",
    "code_version",
    "created_with",
    "inputs",
    "outputs",
    "hidden",
    "activation",
    "input_mean",
    "input_std",
    "output_mean",
    "output_std",
    "input_min",
    "input_max",
    "params",
    "weights_file",
    "weights_sha256",
)
INPUT_VECTORS = ("input_mean", "input_std", "input_min", "input_max")
# What a card may describe at all (the firmware takes far less: see train.MAX_HIDDEN_WIDTH).
MAX_CARD_WIDTH = 4096
MAX_CARD_LAYERS = 16
OUTPUT_VECTORS = ("output_mean", "output_std")

# The firmware's status bit for "input or apex estimate outside the trained region"
# (host/protocol/slipsense.dbc, APEX_ESTIMATE.Status comment); the host estimator sets the same bit.
STATUS_OUT_OF_REGION = status_bit("out_of_region")
# The consistency check's bit (APEX_ESTIMATE.Status): |residual| above the card's limit.
STATUS_INCONSISTENT = status_bit("inconsistent")
# Keys of a card's "consistency" entry besides the network's own.
CHECK_KEYS = ("target", "limit", "inputs", "outputs", "hidden", "input_mean", "input_std",
              "output_mean", "output_std", "input_min", "input_max", "weights_file",
              "weights_sha256")


class ModelError(ValueError):
    """A file that is not a valid slipsense model, with a message naming the file and field."""


def code_version() -> str:
    """`git describe` of the checkout, or "unknown" outside a git checkout."""
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else "unknown"


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def build_mlp(n_in: int, hidden: list[int], n_out: int) -> torch.nn.Sequential:
    """The estimator's network: Linear/ReLU pairs for each hidden width, then a Linear."""
    import torch

    layers: list[torch.nn.Module] = []
    width = n_in
    for h in hidden:
        layers += [torch.nn.Linear(width, h), torch.nn.ReLU()]
        width = h
    layers.append(torch.nn.Linear(width, n_out))
    return torch.nn.Sequential(*layers)


@dataclass
class LoadedModel:
    """A model card with its network's weights; ``predict`` works in physical non-dimensional
    units (with torch)."""

    card: dict[str, Any]
    state: dict[str, np.ndarray]  # the weights by state_dict key, as stored (float32)
    card_path: Path
    check: LoadedModel | None = None  # the consistency check (its card: the "consistency" entry)
    selfcal: LoadedModel | None = None  # the bias network (the "self_calibration" entry)
    switch_noise: LoadedModel | None = None  # the "switch_noise" entry (estimator.switch_noise)
    _net: torch.nn.Sequential | None = field(default=None, repr=False, compare=False)

    @property
    def net(self) -> torch.nn.Sequential:
        """The float network (needs torch), built from the weights on first use."""
        if self._net is None:
            import torch

            net = build_mlp(len(self.card["inputs"]), list(self.card["hidden"]),
                            self.state[_last_key(self.state, "weight")].shape[0])
            net.load_state_dict({k: torch.from_numpy(v.copy()) for k, v in self.state.items()},
                                strict=True)
            net.eval()
            self._net = net
        return self._net

    def layers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(weight (n_out, n_in), bias (n_out,)) per Linear layer, first to last, float64."""
        n = len(self.card["hidden"]) + 1
        return [(self.state[f"{2 * i}.weight"].astype(np.float64),
                 self.state[f"{2 * i}.bias"].astype(np.float64)) for i in range(n)]

    @property
    def name(self) -> str:
        return str(self.card["name"])

    @property
    def inputs(self) -> tuple[str, ...]:
        return tuple(self.card["inputs"])

    @property
    def outputs(self) -> tuple[str, ...]:
        return tuple(self.card["outputs"])

    def predict(self, X: np.ndarray) -> np.ndarray:
        """(N, n_inputs) features in card order -> (N, 4) outputs (xdot, y, xdot_next, y_next);
        for a consistency check (N, 1) residuals."""
        import torch

        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != len(self.inputs):
            raise ValueError(
                f"model {self.name!r} takes {len(self.inputs)} inputs {list(self.inputs)}, "
                f"got an array of shape {X.shape}"
            )
        c = self.card
        xn = (X - np.asarray(c["input_mean"])) / np.asarray(c["input_std"])
        with torch.no_grad():
            yn = self.net(torch.from_numpy(xn.astype(np.float32))).numpy().astype(np.float64)
        return yn * np.asarray(c["output_std"]) + np.asarray(c["output_mean"])

    def status(self, X: np.ndarray, estimates: np.ndarray | None = None) -> np.ndarray:
        """uint8 status per row: STATUS_OUT_OF_REGION where any input lies outside the trained
        region [input_min, input_max] (or is not finite) or the apex estimate outside the
        trained state range (state_box; `estimates`: predict(X), computed when not given), and
        STATUS_INCONSISTENT where the consistency check fires; else 0."""
        X = np.asarray(X, dtype=np.float64)
        inside = inside_box(X, self.card["input_min"], self.card["input_max"])
        if state_box(self.card) is not None and len(X):
            inside &= ~outside_state_box(self.card,
                                         self.predict(X) if estimates is None else estimates)
        status = np.where(inside, 0, STATUS_OUT_OF_REGION).astype(np.uint8)
        if self.check is not None:
            flagged = ~(np.abs(self.residual(X)) <= self.check.card["limit"])  # NaN flags too
            status |= np.where(flagged, STATUS_INCONSISTENT, 0).astype(np.uint8)
        return status

    @property
    def innovation_limit(self) -> float | None:
        """The two-window check's limit on |y_i - previous y_next| (estimator.innovation),
        non-dimensional; None: the model has no such check."""
        rule = self.innovation_rule
        return None if rule is None else rule.limit

    @property
    def innovation_rule(self):
        """The two-window check as estimator.innovation.InnovationRule (None: none)."""
        from slipsense.model_export.estimator.innovation import InnovationRule

        return InnovationRule.from_entry(self.card.get("innovation"),
                                         self.card.get("switch_noise"))

    def pair_noise(self, X_prev: np.ndarray, X: np.ndarray) -> np.ndarray:
        """(N,) switch-noise residuals (non-dimensional time) of consecutive windows (features
        in card order, X_prev window i-1); NaN where a window is not finite."""
        from slipsense.model_export.estimator.switch_noise import pair_inputs

        if self.switch_noise is None:
            raise ModelError(f"model {self.name!r} has no switch-noise network")
        P = pair_inputs(X_prev, X, self.inputs)
        out = np.full(len(P), np.nan)
        ok = np.isfinite(P).all(axis=1)
        if ok.any():
            out[ok] = self.switch_noise.predict(P[ok])[:, 0]
        return out

    def residual(self, X: np.ndarray) -> np.ndarray:
        """(N,) consistency residuals (non-dimensional time) of features in card order."""
        if self.check is None:
            raise ModelError(f"model {self.name!r} has no consistency check")
        cols = [list(self.inputs).index(n) for n in self.check.inputs]
        return self.check.predict(np.asarray(X, dtype=np.float64)[:, cols])[:, 0]


    def bias_innovation(self, X: np.ndarray) -> np.ndarray:
        """(N,) timing-bias sums (non-dimensional time) the self-calibration's network reads in
        features in card order."""
        if self.selfcal is None:
            raise ModelError(f"model {self.name!r} has no self-calibration network")
        cols = [list(self.inputs).index(n) for n in self.selfcal.inputs]
        return self.selfcal.predict(np.asarray(X, dtype=np.float64)[:, cols])[:, 0]


def inside_box(X: np.ndarray, lo: Any, hi: Any) -> np.ndarray:
    """(N,) True where every input of the row lies in [lo, hi] (a network's trained region;
    NaN is outside)."""
    X = np.asarray(X, dtype=np.float64)
    return np.all((X >= np.asarray(lo)) & (X <= np.asarray(hi)), axis=1)


def state_box(card: dict[str, Any]) -> tuple[np.ndarray, np.ndarray] | None:
    """(low, high) of the apex estimate (x', y) the status accepts: the card's ranges.state
    widened by STATE_MARGIN; None for a network without that range (a check's)."""
    state = card.get("ranges", {}).get("state")
    if state is None or list(card.get("outputs", [])) != list(OUTPUTS):
        return None
    lo = np.array([state["xdot"][0], state["y"][0]], dtype=np.float64) - STATE_MARGIN
    hi = np.array([state["xdot"][1], state["y"][1]], dtype=np.float64) + STATE_MARGIN
    return lo, hi


def outside_state_box(card: dict[str, Any], estimates: np.ndarray) -> np.ndarray:
    """(N,) True where the apex estimate (estimates[:, :2], non-dimensional) lies outside
    state_box(card); all False for a network without that range."""
    apex = np.asarray(estimates)[:, :2]
    box = state_box(card)
    if box is None:
        return np.zeros(len(apex), dtype=bool)
    return np.any((apex < box[0]) | (apex > box[1]), axis=1)


def resolve_card_path(model: str | Path) -> Path:
    """A model given as a card path, a weights path, a model folder (`slipsense build-model
    --out DIR`: the one card in it) or a bare name in model_export/models/."""
    p = Path(model)
    if p.is_dir():
        cards = sorted(p.glob("*.json"))
        if len(cards) != 1:
            found = ", ".join(c.name for c in cards) or "none"
            raise ModelError(f"{p}: a model folder holds exactly one model card (NAME.json); "
                             f"found {found}")
        return cards[0]
    if p.suffix in (".pt", ".npz"):
        p = p.with_suffix(".json")
    elif p.suffix != ".json" and p.is_file():
        raise ModelError(f"{p}: not a model card (give NAME.json, NAME.npz or a committed name)")
    elif p.suffix != ".json":
        if p.parent == Path(".") and not p.exists():
            p = MODELS_DIR / f"{p.name}.json"
        else:
            p = p.with_suffix(".json")
    return p


def check_card(card: Any, path: Path) -> dict[str, Any]:
    """The card, if it would load; else ModelError naming the file and field."""
    if not isinstance(card, dict):
        raise ModelError(f"{path}: not a model card (top level is not a JSON object)")
    missing = [k for k in REQUIRED_KEYS if k not in card]
    if missing:
        raise ModelError(f"{path}: not a model card: missing key(s) {missing}")
    if not (isinstance(card["inputs"], list) and all(isinstance(n, str) for n in card["inputs"])):
        raise ModelError(f"{path}: field 'inputs' must be a list of feature names")
    try:
        check_inputs(card["inputs"])
    except (ValueError, TypeError) as exc:
        raise ModelError(f"{path}: field 'inputs': {exc}") from None
    for key in ("name", "weights_file", "weights_sha256"):
        if not isinstance(card[key], str) or not card[key]:
            raise ModelError(f"{path}: field {key!r} must be a non-empty string")
    if card["outputs"] != list(OUTPUTS):
        raise ModelError(f"{path}: field 'outputs' must be {list(OUTPUTS)}, got {card['outputs']}")
    if card["activation"] != "relu":
        raise ModelError(f"{path}: field 'activation': only 'relu' is supported")
    _check_hidden(card["hidden"], f"{path}: field 'hidden'")
    _check_vectors(card, path, len(OUTPUTS))
    if "consistency" in card:
        _check_consistency(card["consistency"], path)
    if "self_calibration" in card:
        _check_selfcal(card["self_calibration"], path)
    if "innovation" in card:
        _check_innovation(card["innovation"], path)
    if "switch_noise" in card:
        _check_switch_noise(card, path)
    return card


def _check_switch_noise(card: dict[str, Any], path: Path) -> None:
    """The "switch_noise" entry (estimator.switch_noise): it teaches a learned two-window
    limit, so the card needs one."""
    from slipsense.model_export.estimator.switch_noise import PAIR_INPUTS

    sn = card["switch_noise"]
    keys = tuple(k for k in (*CHECK_KEYS, "scale") if k != "limit")
    where = _check_sub_network(sn, "switch_noise", path, PAIR_INPUTS, keys)
    if not (_number(sn["scale"]) and 0 < sn["scale"] < 1e4):
        raise ModelError(f"{where}: scale must be a number in (0, 1e4), got {sn['scale']!r}")
    if (card.get("innovation") or {}).get("floor") is None:
        raise ModelError(f"{where}: needs an 'innovation' entry with a floor (a learned "
                         "limit) to teach")


def _check_innovation(c: Any, path: Path) -> None:
    """The "innovation" entry (estimator.innovation): the two-window check's limit."""
    lim = c.get("limit") if isinstance(c, dict) else None
    if not (_number(lim) and lim > 0):
        raise ModelError(f"{path}: field 'innovation' must be an object with a positive "
                         f"'limit', got {c!r}")
    floor = c.get("floor")
    if floor is None:
        return
    gain, shift = c.get("gain"), c.get("rate_shift")
    if not (_number(floor) and 0 < floor <= lim and _number(gain) and 1 <= gain <= 16
            and isinstance(shift, int) and not isinstance(shift, bool) and 1 <= shift <= 8):
        raise ModelError(f"{path}: field 'innovation' with a 'floor' needs 0 < floor <= limit, "
                         f"a 'gain' in [1, 16] and an integer 'rate_shift' in 1..8, got {c!r}")


def _number(v: Any) -> bool:
    """A finite JSON number (not a bool)."""
    return isinstance(v, int | float) and not isinstance(v, bool) and _finite(v)


def _check_hidden(hidden: Any, where: str) -> None:
    """Hidden widths: positive integers, and few and small enough to build (a card is checked
    before its network is allocated: a width of 10^9 would take all the memory there is)."""
    if not (isinstance(hidden, list) and 1 <= len(hidden) <= MAX_CARD_LAYERS
            and all(isinstance(h, int) and not isinstance(h, bool) and 0 < h <= MAX_CARD_WIDTH
                    for h in hidden)):
        raise ModelError(f"{where} must be a list of 1 to {MAX_CARD_LAYERS} positive integers "
                         f"of at most {MAX_CARD_WIDTH}")


def _check_sub_network(entry: Any, key: str, path: Path, inputs: tuple[str, ...],
                       keys: tuple[str, ...]) -> str:
    """What every sub-network entry (check, self-calibration, switch noise) needs: an object
    with `keys`, these inputs and the one residual output, a hidden list and scalings. Returns
    the entry's name for further messages."""
    where = f"{path}: field '{key}'"
    if not isinstance(entry, dict):
        raise ModelError(f"{where} must be an object")
    missing = [k for k in keys if k not in entry]
    if missing:
        raise ModelError(f"{where}: missing key(s) {missing}")
    if entry["inputs"] != list(inputs) or entry["outputs"] != list(CHECK_OUTPUTS):
        raise ModelError(f"{where}: inputs must be {list(inputs)}, outputs "
                         f"{list(CHECK_OUTPUTS)}")
    _check_hidden(entry["hidden"], f"{where}: hidden")
    _check_vectors(entry, path, len(CHECK_OUTPUTS))
    return where


def _check_consistency(c: Any, path: Path) -> None:
    where = _check_sub_network(c, "consistency", path, HISTORY_INPUTS, CHECK_KEYS)
    if c["target"] not in CHECK_TARGETS:
        raise ModelError(f"{where}: target must be one of {list(CHECK_TARGETS)}")
    lim = c["limit"]
    if not (_number(lim) and lim > 0):
        raise ModelError(f"{where}: limit must be a positive number, got {lim!r}")


def _check_selfcal(sc: Any, path: Path) -> None:
    """The "self_calibration" entry: a network like the check's, with target timing_bias, and
    the filter's constants."""
    from slipsense.model_export.estimator.selfcal import SELFCAL_MAX_WINDOW

    keys = tuple(k for k in (*CHECK_KEYS, "window", "clip", "noise") if k != "limit")
    where = _check_sub_network(sc, "self_calibration", path, HISTORY_INPUTS, keys)
    if sc["target"] != "timing_bias":
        raise ModelError(f"{where}: target must be 'timing_bias'")
    w = sc["window"]
    if not (isinstance(w, int) and not isinstance(w, bool) and 1 <= w <= SELFCAL_MAX_WINDOW):
        raise ModelError(f"{where}: window must be an integer in 1..{SELFCAL_MAX_WINDOW}")
    for key, low in (("clip", 0.0), ("noise", -1.0), ("deadband", -1.0)):
        v = sc.get(key, 0.0)  # deadband is optional: 0, one standard deviation bounds
        if not (_number(v) and low < v < 1.0):
            raise ModelError(f"{where}: {key} must be a number in ({low:g}, 1) "
                             f"(non-dimensional time), got {v!r}")
    for key in ("noise", "deadband"):
        if sc.get(key, 0.0) < 0:
            raise ModelError(f"{where}: {key} must be >= 0")
    corner = sc.get("learn_corner")  # optional: every estimate teaches the filter
    if corner is not None and not (isinstance(corner, list) and len(corner) == 2
                                   and all(_number(v) and 0 < v < 100 for v in corner)):
        raise ModelError(f"{where}: learn_corner must be [x', y], two numbers in (0, 100) "
                         f"(non-dimensional), got {corner!r}")


def _finite(x: float) -> bool:
    """A JSON number a float64 can hold: an integer past 1e308 or beyond int64 included."""
    try:
        return math.isfinite(float(x))
    except OverflowError:
        return False


def _check_vectors(card: dict[str, Any], path: Path, n_outputs: int) -> None:
    for keys, n, what in (
        (INPUT_VECTORS, len(card["inputs"]), "inputs"),
        (OUTPUT_VECTORS, n_outputs, "outputs"),
    ):
        for k in keys:
            v = card[k]
            if not (
                isinstance(v, list) and len(v) == n
                and all(isinstance(e, int | float) and not isinstance(e, bool) for e in v)
            ):
                raise ModelError(
                    f"{path}: field {k!r} must be a list of {n} numbers (one per {what})"
                )
            if not all(_finite(e) for e in v):
                raise ModelError(f"{path}: field {k!r} has a non-finite entry")
    for k in ("input_std", "output_std"):
        if min(card[k]) <= 0:
            raise ModelError(f"{path}: field {k!r} must be positive")
    if any(lo > hi for lo, hi in zip(card["input_min"], card["input_max"], strict=True)):
        raise ModelError(f"{path}: field 'input_min' exceeds 'input_max' for some input")


def load_model(model: str | Path) -> LoadedModel:
    """Load a model from its card path (NAME.json), weights path (NAME.npz) or a committed name.

    Raises ModelError with the file and field for anything that is not a valid model.
    """
    path = resolve_card_path(model)
    if not path.is_file():
        raise ModelError(f"{path}: model card not found")
    try:
        card = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise ModelError(f"{path}: not a model card (not UTF-8 text)") from None
    except json.JSONDecodeError as exc:
        raise ModelError(
            f"{path}: not a model card (invalid JSON at line {exc.lineno}: {exc.msg})"
        ) from None
    card = check_card(card, path)
    net = _load_net(path, card, len(OUTPUTS))
    sub: dict[str, LoadedModel | None] = {}
    for key, suffix in SUB_NETWORKS.items():
        c = card.get(key)
        sub[suffix] = None if c is None else LoadedModel(
            card=dict(c, name=f"{card['name']}_{suffix}"),
            state=_load_net(path, c, len(CHECK_OUTPUTS)), card_path=path)
    return LoadedModel(card=card, state=net, card_path=path, check=sub["check"],
                       selfcal=sub["selfcal"], switch_noise=sub["noise"])


def _last_key(state: dict[str, np.ndarray], kind: str) -> str:
    return max((k for k in state if k.endswith(f".{kind}")), key=lambda k: int(k.split(".")[0]))


def _read_weights(weights: Path) -> dict[str, np.ndarray]:
    """A weights file as float32 arrays by state_dict key: .npz with numpy alone, .pt with torch."""
    if weights.suffix == ".npz":
        try:
            with np.load(weights, allow_pickle=False) as z:
                return {k: np.asarray(z[k], dtype=np.float32) for k in z.files}
        except Exception as exc:  # zipfile and numpy raise many types for a corrupt file
            raise ModelError(f"{weights}: not an .npz of weights ({type(exc).__name__}: "
                             f"{exc})") from None
    try:
        import torch
    except ImportError:
        raise ModelError(f"{weights}: a torch state_dict needs torch to read; store the "
                         "weights as .npz (slipsense train writes .npz)") from None
    try:
        state = torch.load(weights, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a corrupt file
        raise ModelError(
            f"{weights}: not a torch state_dict ({type(exc).__name__}: {exc})"
        ) from None
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ModelError(f"{weights}: not a torch state_dict")
    return {str(k): v.detach().cpu().float().numpy() for k, v in state.items()}


def _load_net(path: Path, card: dict[str, Any], n_outputs: int) -> dict[str, np.ndarray]:
    """The weights a card (or its consistency entry) names, checked against its sha256 and
    against the card's shape: Linear layers n_in -> hidden... -> n_outputs."""
    weights = path.parent / str(card["weights_file"])
    if not weights.is_file():
        raise ModelError(f"{path}: weights file {weights} not found (field 'weights_file')")
    if file_sha256(weights) != card["weights_sha256"]:
        raise ModelError(f"{weights}: sha256 does not match the card's 'weights_sha256'")
    state = _read_weights(weights)
    widths = [len(card["inputs"]), *[int(h) for h in card["hidden"]], n_outputs]
    want = {}
    for i, (n_in, n_out) in enumerate(zip(widths, widths[1:], strict=False)):
        want[f"{2 * i}.weight"] = (n_out, n_in)
        want[f"{2 * i}.bias"] = (n_out,)
    got = {k: tuple(v.shape) for k, v in state.items()}
    if got != want:
        missing = sorted(set(want) - set(got))
        extra = sorted(set(got) - set(want))
        wrong = sorted(k for k in set(want) & set(got) if want[k] != got[k])
        detail = "; ".join(x for x in (
            f"missing {missing}" if missing else "", f"unexpected {extra}" if extra else "",
            ", ".join(f"{k} is {got[k]}, the card says {want[k]}" for k in wrong)) if x)
        raise ModelError(
            f"{weights}: weights do not match the card (inputs {len(card['inputs'])}, hidden "
            f"{card['hidden']}, outputs {n_outputs}): {detail}"
        )
    return state


def weights_bytes(net: torch.nn.Sequential) -> bytes:
    """A network's weights as the bytes of an .npz (what save_model and attach_check write)."""
    import io

    buf = io.BytesIO()
    np.savez(buf, **{k: v.detach().cpu().float().numpy() for k, v in net.state_dict().items()})
    return buf.getvalue()


def save_model(net: torch.nn.Sequential, card: dict[str, Any], directory: Path) -> Path:
    """Write NAME.npz and NAME.json into directory (card gets weights_file/sha256); return the
    card path."""
    from slipsense.outputs import output_set

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    name = str(card["name"])
    weights = directory / f"{name}.npz"
    data = weights_bytes(net)
    card = dict(
        card,
        version=card.get("version", CARD_VERSION),
        weights_file=weights.name,
        weights_sha256=hashlib.sha256(data).hexdigest(),
    )
    path = directory / f"{name}.json"
    check_card(card, path)  # a card that would not load is refused before anything is written
    output_set({weights: data, path: (json.dumps(card, indent=2) + "\n").encode()})
    return path


# The networks a card holds besides its estimator: card key -> weights file suffix.
SUB_NETWORKS = {"consistency": "check", "self_calibration": "selfcal", "switch_noise": "noise"}


def update_card(card_path: Path, change: Callable[[dict[str, Any]], None]) -> None:
    """Apply change to a card's JSON and replace the card atomically, checked before anything is
    written (a constant measured for a trained model: the two-window limit, the deadband)."""
    from slipsense.outputs import output_set

    card_path = Path(card_path)
    card = json.loads(card_path.read_text(encoding="utf-8"))
    change(card)
    check_card(card, card_path)
    output_set({card_path: (json.dumps(card, indent=2) + "\n").encode()})


def attach_check(card_path: Path, net: torch.nn.Sequential, entry: dict[str, Any],
                 key: str = "consistency") -> Path:
    """Write a sub-network's weights beside a card (NAME_check.npz for "consistency",
    NAME_selfcal.npz for "self_calibration") and add its entry to the card; the card is replaced
    atomically. Returns the card path."""
    from slipsense.outputs import output_set

    card_path = Path(card_path)
    card = json.loads(card_path.read_text(encoding="utf-8"))
    weights = card_path.with_name(f"{card['name']}_{SUB_NETWORKS[key]}.npz")
    data = weights_bytes(net)
    card[key] = dict(entry, weights_file=weights.name,
                     weights_sha256=hashlib.sha256(data).hexdigest())
    check_card(card, card_path)  # refused before anything is written
    output_set({weights: data, card_path: (json.dumps(card, indent=2) + "\n").encode()})
    return card_path
