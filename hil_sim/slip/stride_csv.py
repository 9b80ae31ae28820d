"""CSV in/out for `slipsense stride`: one stride per row through the batch path.

Input columns xdot, y, phi_td, zeta_td and optionally h (ground height of that touchdown), in any
order; output columns t_fall, t_stance, t_rise, xdot_next, y_next, failure (empty or a Failure
word; undefined numbers of a failed stride are "nan"). Bad input raises ValueError naming the file,
line and field, and nothing is written.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from slipsense.hil_sim.slip.batch import stride_batch
from slipsense.hil_sim.slip.model import (
    ApexState,
    Failure,
    SlipParams,
    TouchdownCommand,
    check_finite,
)

IN_REQUIRED = ("xdot", "y", "phi_td", "zeta_td")
IN_OPTIONAL = ("h",)
OUT_COLUMNS = ("t_fall", "t_stance", "t_rise", "xdot_next", "y_next", "failure")
CHUNK = 20_000  # rows per batch call (and per progress-bar tick)


def csv_rows(reader, where, error: type[Exception] = ValueError):
    """The reader's rows; a line the csv module cannot parse (a field over its limit) raises
    ``error(f"{where(line)}: {reason}")``, naming the file and line."""
    while True:
        try:
            row = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            raise error(f"{where(reader.line_num)}: {exc}") from None
        yield row


def read_strides(path: Path) -> dict[str, np.ndarray]:
    """Parse and validate the input CSV; arrays keyed by column (h filled with 0 when absent)."""
    try:  # utf-8-sig: a spreadsheet's byte-order mark is not part of the first column's name
        text = Path(path).read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        line = Path(path).read_bytes()[: exc.start].count(b"\n") + 1
        raise ValueError(f"{path} line {line}: not UTF-8 text") from None
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror}") from None
    with io.StringIO(text, newline="") as f:
        reader = csv.reader(f)
        rows = csv_rows(reader, lambda n: f"{path} line {n}")
        header = next(rows, None)
        if header is None:
            raise ValueError(f"{path}: empty file, expected a header {','.join(IN_REQUIRED)}[,h]")
        header = [c.strip() for c in header]
        missing = [c for c in IN_REQUIRED if c not in header]
        unknown = [c for c in header if c not in IN_REQUIRED + IN_OPTIONAL]
        if missing:
            raise ValueError(f"{path} line 1: missing column(s) {', '.join(missing)}")
        if unknown:
            raise ValueError(f"{path} line 1: unknown column(s) {', '.join(unknown)}")
        if len(set(header)) != len(header):
            raise ValueError(f"{path} line 1: a column appears twice")
        cols: dict[str, list[float]] = {c: [] for c in IN_REQUIRED + IN_OPTIONAL}
        for row in rows:
            where = f"{path} line {reader.line_num}"
            if not row or all(not c.strip() for c in row):
                continue  # blank line
            if len(row) != len(header):
                raise ValueError(f"{where}: expected {len(header)} fields, got {len(row)}")
            raw = dict(zip(header, row, strict=True))
            try:
                vals = {c: check_finite(c, raw[c].strip()) for c in header}
                ApexState(vals["xdot"], vals["y"])
                TouchdownCommand(vals["phi_td"], vals["zeta_td"])
            except ValueError as exc:
                raise ValueError(f"{where}, field {exc}") from None
            for c in cols:
                cols[c].append(vals.get(c, 0.0))
    return {c: np.asarray(v, dtype=float) for c, v in cols.items()}


def _fmt(v: float) -> str:
    return repr(float(v)) if np.isfinite(v) else "nan"


def write_results(path: Path, results: dict[str, np.ndarray],
                  inputs: tuple[Path, ...] = ()) -> None:
    """Complete or not written at all (slipsense.outputs), never over one of the inputs."""
    from slipsense.outputs import output_file

    path.parent.mkdir(parents=True, exist_ok=True)
    with output_file(path, "w", inputs, newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(OUT_COLUMNS)
        n = len(results["failure"])
        for i in range(n):
            nums = [_fmt(results[c][i]) for c in OUT_COLUMNS[:-1]]
            w.writerow(nums + [Failure(int(results["failure"][i])).word])


def run_strides(
    params: SlipParams, rows: dict[str, np.ndarray], progress: bool = True
) -> dict[str, np.ndarray]:
    """The batch path over all rows, in chunks, with a progress bar for large files."""
    from slipsense.progress import bar as progress_bar

    n = len(rows["xdot"])
    out = {c: np.empty(n) for c in OUT_COLUMNS[:-1]}
    out["failure"] = np.zeros(n, dtype=np.int8)
    with progress_bar(total=n, unit="stride", show=progress and n > CHUNK) as bar:
        for s in range(0, n, CHUNK):
            sl = slice(s, s + CHUNK)
            b = stride_batch(params, rows["xdot"][sl], rows["y"][sl], rows["phi_td"][sl],
                             rows["zeta_td"][sl], rows["h"][sl])
            for c in out:
                out[c][sl] = getattr(b, c)
            bar.update(len(b))
    return out
