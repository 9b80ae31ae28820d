"""`slipsense estimate`: apex estimates for a CSV of switch measurements and commands.

Input: a header line naming at least the model's inputs (estimator.features; extra columns
are ignored), then one row per stride. Output: xdot,y,xdot_next,y_next,status, one row per input
row, in order. status is a bit field shared with the firmware (APEX_ESTIMATE.Status in
host/protocol/slipsense.dbc); the host sets bit 1 (OUT_OF_REGION) when any input lies outside
the region the model was trained on, and still reports the estimate.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from slipsense.hil_sim.slip.stride_csv import csv_rows
from slipsense.model_export.estimator.dynamics import DynamicsCheck, clean_pairs, dynamics_check
from slipsense.model_export.estimator.features import OUTPUTS, TIMING_BIAS_SIGNS
from slipsense.model_export.estimator.selfcal import LEARNED_BIAS_FLOOR
from slipsense.model_export.estimator.si_units import SiColumns


class CsvError(ValueError):
    """Bad input CSV; the message names the file, line and column."""


# A plain decimal number: what a CSV of measurements holds (Python's float() also takes "1_0",
# "infinity" and surrounding junk, none of which is a measurement).
PLAIN_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def read_columns(path: Path, columns: Sequence[str],
                 line_numbers: list[int] | None = None) -> np.ndarray:
    """Read the named numeric columns of a CSV file into an (N, len(columns)) float64 array.

    Line numbers in errors count the header as line 1; ``line_numbers``, if given, receives the
    line of every row returned.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise CsvError(f"{path}: file not found") from None
    except OSError as exc:  # a folder, no permission
        raise CsvError(f"{path}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise CsvError(f"{path}: not a text CSV file (not UTF-8)") from None
    rows = csv_rows(csv.reader(text.splitlines()), lambda n: f"{path}: line {n}", CsvError)
    header = next(rows, None)
    if header is None or not any(h.strip() for h in header):
        raise CsvError(
            f"{path}: line 1: empty file, expected a header with columns {list(columns)}"
        )
    names = [h.strip() for h in header]
    twice = sorted({c for c in columns if names.count(c) > 1})
    if twice:
        raise CsvError(f"{path}: line 1: column(s) {twice} appear more than once")
    missing = [c for c in columns if c not in names]
    if missing:
        raise CsvError(
            f"{path}: line 1: missing column(s) {missing} (header has {names}; "
            f"the model needs {list(columns)})"
        )
    idx = [names.index(c) for c in columns]
    out: list[list[float]] = []
    for line, row in enumerate(rows, start=2):
        if not row or all(not cell.strip() for cell in row):
            continue  # blank lines carry no data
        if len(row) != len(names):
            raise CsvError(f"{path}: line {line}: {len(row)} fields, header has {len(names)}")
        values = []
        for c, k in zip(columns, idx, strict=True):
            cell = row[k].strip()
            if not PLAIN_NUMBER.fullmatch(cell) and cell.lower() not in ("nan", "inf", "-inf"):
                raise CsvError(
                    f"{path}: line {line}: column {c!r}: {cell[:40]!r} is not a number"
                )
            v = float(cell)
            if not math.isfinite(v):
                raise CsvError(f"{path}: line {line}: column {c!r}: {cell!r} is not finite")
            values.append(v)
        out.append(values)
        if line_numbers is not None:
            line_numbers.append(line)
    if not out:
        raise CsvError(f"{path}: no data rows after the header")
    return np.array(out, dtype=np.float64)


# What a switch and a controller can produce: a phase lasts some time (the durations are the
# inputs a timing bias moves), a leg touches down at an angle in (0, pi) (all LEG_COMMAND
# carries) and at a positive length.
_DURATIONS = tuple(TIMING_BIAS_SIGNS)
_ANGLES = ("phi_td", "phi_td_prev")
_LENGTHS = ("zeta_td", "zeta_td_prev")


def impossible_rows(X: np.ndarray, inputs: Sequence[str]) -> tuple[np.ndarray, int, str]:
    """Rows holding a value no stride can have (a duration <= 0, a touchdown angle outside
    (0, pi), a leg length <= 0), the first of them and what is wrong there (-1, '' if none)."""
    rules = [(_DURATIONS, lambda v: v > 0, "a duration must be > 0"),
             (_ANGLES, lambda v: (v > 0) & (v < math.pi), "a touchdown angle lies in (0, pi) rad"),
             (_LENGTHS, lambda v: v > 0, "a leg length must be > 0")]
    mask = np.zeros(len(X), dtype=bool)
    first: tuple[int, str] | None = None
    for names, ok, why in rules:
        for name in names:
            if name not in inputs:
                continue
            k = list(inputs).index(name)
            bad = ~ok(X[:, k])
            mask |= bad
            rows = np.flatnonzero(bad)
            if rows.size and (first is None or rows[0] < first[0]):
                first = (int(rows[0]), f"column {name!r}: {X[rows[0], k]:g} ({why})")
    return (mask, -1, "") if first is None else (mask, *first)


def read_measurements(path: Path, inputs: Sequence[str], robot, si: SiColumns | None = None,
                      extra: Sequence[str] = (), warn: Callable[[str], None] | None = None
                      ) -> tuple[np.ndarray, np.ndarray, list[int], np.ndarray]:
    """The model's inputs from a CSV (non-dimensional; from SI with `si`), its `extra` columns
    as read, each row's line, and the rows holding a value no stride can have: those are still
    estimated (and must be flagged, `flag_impossible`) but `warn` gets one line naming the first,
    since they mean a mix-up of columns or units. A value the bus cannot carry (no int32 raw
    value) is a CsvError naming the line: one rule for every backend."""
    from slipsense.model_export.fixedpoint.quantize import RawRangeError, features_to_raw

    lines: list[int] = []
    table = read_columns(path, [*inputs, *extra], lines)
    X, more = table[:, :len(inputs)], table[:, len(inputs):]
    impossible, row, what = impossible_rows(X, inputs)
    if impossible.any() and warn is not None:
        warn(f"{path}: {int(impossible.sum())} row(s) hold values no stride can have (first: "
             f"line {lines[row]}, {what}): estimated and flagged out of region; check the "
             "columns and their units")
    if si is not None:
        X = si.to_model(X, inputs)
    try:
        features_to_raw(X, inputs, robot)
    except RawRangeError as exc:
        raise CsvError(f"{path}: line {lines[exc.row]}: {exc.what}") from None
    return X, more, lines, impossible


def runs_of(run: np.ndarray, lines: Sequence[int], path: Path):
    """The rows' runs (estimator.selfcal.Runs) from a file's `run` column: integer run numbers,
    each run's rows together; else a CsvError naming the line."""
    from slipsense.model_export.estimator.selfcal import Runs

    bad = np.flatnonzero((run != np.round(run)) | (np.abs(run) > 2**53))
    if bad.size:
        raise CsvError(f"{path}: line {lines[bad[0]]}: column 'run': "
                       f"{float(run[bad[0]]):g} is not an integer run number")
    try:
        return Runs.from_ids(run.astype(np.int64), lambda r: f"{path}: line {lines[r]}")
    except ValueError as exc:
        raise CsvError(str(exc)) from None


def model_for(model_arg: str | Path, in_path: Path, out_path: Path):
    """The model an estimate runs, after checking that OUT can be written without touching IN
    (its folder made)."""
    from slipsense.model_export.estimator.card import load_model
    from slipsense.outputs import check_output

    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    check_output(out_path, [in_path])
    return load_model(model_arg)


def read_runs(path: Path, inputs: Sequence[str], robot, si: SiColumns | None = None,
              warn: Callable[[str], None] | None = None):
    """read_measurements of a file with a `run` column: (X, its runs, the impossible rows)."""
    X, more, lines, impossible = read_measurements(path, inputs, robot, si, ["run"], warn)
    return X, runs_of(more[:, 0], lines, path), impossible


def flag_impossible(status: np.ndarray, impossible: np.ndarray) -> np.ndarray:
    """Status with OUT_OF_REGION set on the impossible rows (whatever the model's region)."""
    from slipsense.model_export.estimator.card import STATUS_OUT_OF_REGION

    return np.where(impossible, status | STATUS_OUT_OF_REGION, status).astype(np.uint8)


def warn_outside_states(model, estimates: np.ndarray, warn: Callable[[str], None] | None
                        ) -> int:
    """Count the rows whose apex i estimate (non-dimensional, estimates[:, :2]) lies outside the
    state range the model was trained on (card.state_box: ranges.state plus STATE_MARGIN) and
    tell `warn` so; their status carries OUT_OF_REGION. Returns the count."""
    from slipsense.model_export.estimator.card import outside_state_box

    outside = int(np.count_nonzero(outside_state_box(model.card, estimates)))
    if outside and warn is not None:
        state = model.card["ranges"]["state"]
        (x0, x1), (y0, y1) = state["xdot"], state["y"]
        warn(f"{outside} of {len(estimates)} rows have an apex estimate outside the state range "
             f"model {model.name!r} was trained on (x' {x0:g} to {x1:g}, y {y0:g} to {y1:g}, "
             "non-dimensional): their status says out_of_region, the network was never taught "
             "there (docs/estimator.md, 'Status')")
    return outside


def warn_dynamics(estimates: np.ndarray, status: np.ndarray, prev: np.ndarray, robot,
                  warn: Callable[[str], None] | None, self_calibrated: bool = False
                  ) -> DynamicsCheck | None:
    """The dynamics check (estimator.dynamics) over the file's consecutive pairs whose strides
    both have status 0 (prev: estimator.innovation.previous_rows); `warn` gets its line where the
    strides do not run like the model's leg, pointing to --self-calibrate where the durations
    were not. None for a model without apex i+1 outputs."""
    from slipsense.model_export.estimator.innovation import innovation

    if estimates.ndim != 2 or estimates.shape[1] < 4:
        return None
    check = dynamics_check(innovation(estimates, prev, "xdot"), clean_pairs(status, prev))
    if check.mismatch and warn is not None:
        hint = "" if self_calibrated else "; a switch's bias is learned with --self-calibrate"
        warn(check.describe(math.sqrt(robot.gravity * robot.leg_length), "m/s") + hint
             + " (docs/robot.md, 'How well the leg must be known')")
    return check


def warn_negative_bias(bias: np.ndarray, runs, time_unit_s: float,
                       warn: Callable[[str], None] | None) -> int:
    """Count the runs whose learned timing-bias sum (non-dimensional, after each row's update)
    ends below LEARNED_BIAS_FLOOR and tell `warn` so, in ms of this robot's time: no switch
    learns such a sum, a leg softer than the model's does. Returns the count."""
    if runs.n_runs == 0:
        return 0
    last = np.flatnonzero(np.r_[runs.run[1:] != runs.run[:-1], True])
    final = np.asarray(bias)[last]
    low = int(np.count_nonzero(final < LEARNED_BIAS_FLOOR))
    if low and warn is not None:
        warn(f"{low} of {runs.n_runs} run(s) end with a negative learned timing-bias sum "
             f"(lowest {final.min() * time_unit_s * 1e3:.2f} ms): a contact switch sees "
             "touchdown late and liftoff early, so its sum is not negative; a leg softer than "
             "the model's reads this way, about 1.1 ms per 1% of stiffness at L = 1 m, and "
             "once it is learned the status does not flag it (docs/robot.md, 'How well the leg "
             "must be known')")
    return low


def write_estimates(path: Path, estimates: np.ndarray, status: np.ndarray,
                    inputs: tuple[Path, ...] = (),
                    extra: dict[str, np.ndarray] | None = None) -> None:
    """The estimate table, with `extra` columns after status (the self-calibration's
    timing_bias); complete or not written (slipsense.outputs), never over an input."""
    from slipsense.outputs import output_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    extra = extra or {}
    columns = list(extra.values())
    with output_file(path, "w", inputs, newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow([*OUTPUTS, "status", *extra])
        for k, (row, s) in enumerate(zip(estimates, status, strict=True)):
            w.writerow([f"{v:.6f}" for v in row] + [int(s)] + [f"{c[k]:.7f}" for c in columns])
