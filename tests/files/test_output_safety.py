"""Outputs never destroy a file: an output that is an input or a folder is refused, a failed write
leaves the old file as it was, symlinks and fifos keep being what they are, and a model or an
export is replaced as a whole set or not at all."""

from __future__ import annotations

import errno
import os
import stat
import threading
from pathlib import Path

import numpy as np
import pytest

from slipsense import outputs
from slipsense.host.cli import main
from slipsense.host.logger.synthetic import synthetic_run, write_log
from slipsense.model_export.estimator.dataset import generate
from slipsense.model_export.estimator.features import HISTORY_INPUTS, feature_matrix

STRIDE_CSV = "xdot,y,phi_td,zeta_td\n1.6,1.3,1.95,0.95\n1.8,1.4,2.0,0.97\n"


@pytest.fixture(scope="module")
def estimate_in(tmp_path_factory: pytest.TempPathFactory) -> str:
    ds = generate(40, seed=3, progress=False)
    X = feature_matrix(ds.features(), HISTORY_INPUTS)
    rows = "".join(",".join(f"{v:.9f}" for v in r) + "\n" for r in X)
    return ",".join(HISTORY_INPUTS) + "\n" + rows


def _one_line_error(capsys, needle: str) -> None:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error:" in err[0] and needle in err[0], err


@pytest.mark.parametrize("command", ["estimate", "stride"])
def test_output_equal_to_input_is_refused_and_the_input_kept(command, tmp_path, capsys,
                                                            estimate_in):
    src = tmp_path / "in.csv"
    text = estimate_in if command == "estimate" else STRIDE_CSV
    src.write_text(text)
    alias = tmp_path / "alias.csv"
    alias.symlink_to(src)
    for out in (src, alias):
        assert main([command, "--in", str(src), "--out", str(out)]) == 2
        _one_line_error(capsys, "is also an input")
        assert src.read_text() == text


def test_decode_onto_its_own_log_is_refused(tmp_path, capsys):
    log = tmp_path / "run.log"
    write_log(synthetic_run(strides=5), log)
    before = log.read_bytes()
    assert main(["decode", str(log), "-o", str(log.with_suffix(".csv"))]) == 0
    assert main(["decode", str(log), "-o", str(tmp_path / "run.log")]) == 2
    capsys.readouterr()
    assert log.read_bytes() == before


def test_folder_as_output_is_one_line_error(tmp_path, capsys, estimate_in):
    src = tmp_path / "in.csv"
    src.write_text(estimate_in)
    assert main(["estimate", "--in", str(src), "--out", str(tmp_path)]) == 2
    _one_line_error(capsys, "is a folder")


def test_a_failed_write_leaves_the_old_output_untouched(tmp_path, capsys, monkeypatch,
                                                        estimate_in):
    src, out = tmp_path / "in.csv", tmp_path / "out.csv"
    src.write_text(estimate_in)
    out.write_text("the good earlier result\n")

    def full_disk(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(outputs.os, "fsync", full_disk)
    assert main(["estimate", "--in", str(src), "--out", str(out)]) == 2
    _one_line_error(capsys, "No space left on device")
    assert out.read_text() == "the good earlier result\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.csv", "out.csv"]  # no leftovers


def test_symlink_output_replaces_its_target_and_stays_a_link(tmp_path, estimate_in):
    src, target, link = tmp_path / "in.csv", tmp_path / "real.csv", tmp_path / "link.csv"
    src.write_text(estimate_in)
    target.write_text("old\n")
    target.chmod(0o640)
    link.symlink_to(target)
    assert main(["estimate", "--in", str(src), "--out", str(link)]) == 0
    assert link.is_symlink() and target.read_text().startswith("xdot,y,")
    assert stat.S_IMODE(target.stat().st_mode) == 0o640  # the file's permissions are kept


def test_fifo_output_is_written_through_and_stays_a_fifo(tmp_path, estimate_in):
    src, fifo = tmp_path / "in.csv", tmp_path / "pipe"
    src.write_text(estimate_in)
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    assert main(["estimate", "--in", str(src), "--out", str(fifo)]) == 0
    reader.join(timeout=30)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert got and got[0].startswith(b"xdot,y,") and got[0].count(b"\n") == 41


def test_train_on_a_dataset_with_a_nan_changes_no_model_file(tmp_path, capsys):
    ds = generate(300, seed=4, progress=False)
    ds.targets[7, 1] = np.nan
    path = ds.save(tmp_path / "nan.npz")
    out = tmp_path / "models"
    out.mkdir()
    (out / "m.json").write_text("{}\n")
    (out / "m.npz").write_bytes(b"old weights")
    assert main(["train", "--dataset", str(path), "--name", "m", "--out-dir", str(out),
                 "--epochs", "1", "--quiet"]) == 2
    _one_line_error(capsys, "non-finite value in row 7")
    assert (out / "m.json").read_text() == "{}\n" and (out / "m.npz").read_bytes() == b"old weights"


def test_export_set_is_swapped_in_whole_or_not_at_all(tmp_path, monkeypatch, capsys):
    out = tmp_path / "fw"
    assert main(["export", "--model", "four_input", "--out", str(out), "--name", "x",
                 "--golden", "20"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    calls = {"n": 0}
    real = outputs.os.fsync

    def fail_on_third(fd: int) -> None:
        calls["n"] += 1
        if calls["n"] == 3:  # the last file of the set: the first two are staged already
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        real(fd)

    monkeypatch.setattr(outputs.os, "fsync", fail_on_third)
    assert main(["export", "--model", "four_input", "--out", str(out), "--name", "x",
                 "--golden", "30"]) == 2
    capsys.readouterr()
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before



def test_log_never_overwrites_a_recording_without_force(tmp_path, capsys):
    old = tmp_path / "run.log"
    old.write_text("(0.0) vcan0 080#00\n")
    part = tmp_path / "run.000.log"
    part.write_text("(0.0) vcan0 080#01\n")
    spec = "virtual:never-overwrite"
    assert main(["log", "--bus", spec, "--out", str(old), "--frames", "1"]) == 2
    _one_line_error(capsys, "exists")
    assert old.read_text() == "(0.0) vcan0 080#00\n" and part.exists()
    assert main(["log", "--bus", spec, "--out", str(old), "--duration", "nan"]) == 2
    _one_line_error(capsys, "--duration must be a positive finite number")
    assert main(["log", "--bus", spec, "--out", str(old), "--duration", "0.2", "--force"]) == 0
    assert not part.exists()  # the older recording's parts go with it


def test_sil_refuses_one_file_for_two_outputs(tmp_path, capsys):
    same = tmp_path / "x.log"
    assert main(["sil", "--record", str(same), "--json", str(same), "--no-node"]) == 2
    _one_line_error(capsys, "are the same file")


def _node_pids(port: str) -> list[int]:
    pids = []
    for proc in Path("/proc").iterdir():
        try:
            cmd = (proc / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if cmd and cmd[0].endswith(b"slipsense_node") and any(port.encode() in c for c in cmd):
            pids.append(int(proc.name))
    return pids


def test_sigterm_ends_sil_with_its_node_and_a_complete_recording(tmp_path, node_binary):
    import random
    import signal
    import subprocess
    import sys
    import time

    port = str(random.randint(20000, 60000))
    rec = tmp_path / "run.log"
    proc = subprocess.Popen([sys.executable, "-m", "slipsense", "sil", "--bus",
                             f"udp_multicast:[ff15::5:1]:{port}", "--strides", "100000",
                             "--record", str(rec), "--node", str(node_binary)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60

    def recording() -> int:  # written beside rec, moved to rec when the run ends
        return sum(p.stat().st_size for p in tmp_path.glob(f".{rec.name}.*"))

    while not (_node_pids(port) and recording() > 2000):
        assert time.monotonic() < deadline and proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    assert not rec.exists()  # not before it is complete
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "interrupted" in err, err
    time.sleep(0.5)
    assert _node_pids(port) == []  # the node went with it
    size = rec.stat().st_size
    time.sleep(0.5)
    assert rec.stat().st_size == size  # nothing still appending
    lines = rec.read_text().splitlines()
    assert lines and all(line.startswith("(") and "#" in line for line in lines)
    assert recording() == 0  # no temporary file left


@pytest.mark.parametrize(("argv", "needle"), [
    (["train", "--dataset", "x.npz", "--name", ""], "--name ''"),
    (["train", "--dataset", "x.npz", "--limit", "-5"], "--limit -5"),
    (["export", "--model", "four_input", "--out", "fw", "--golden", "100000000"], "--golden"),
    (["export", "--model", "four_input", "--out", "fw", "--golden", "0"], "--golden"),
])
def test_option_ranges_are_checked_before_anything_runs(argv, needle, tmp_path, capsys,
                                                        monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    _one_line_error(capsys, needle)
    assert list(tmp_path.iterdir()) == []


def test_train_on_too_few_runners_is_a_one_line_error(tmp_path, capsys):
    ds = generate(30, seed=6, chunk_runners=10, progress=False)
    path = ds.save(tmp_path / "small.npz")
    assert main(["train", "--dataset", str(path), "--out-dir", str(tmp_path / "m"),
                 "--quiet"]) == 2
    _one_line_error(capsys, "training needs at least")


def test_plot_of_a_file_without_frames_is_an_error(tmp_path, capsys):
    junk = tmp_path / "junk.log"
    junk.write_text("this is not a bus log\n")
    assert main(["plot", str(junk), "-o", str(tmp_path / "out.png")]) == 2
    _one_line_error(capsys, "nothing to plot")
    assert not (tmp_path / "out.png").exists()


def test_decode_finds_every_rotated_part_in_recording_order(tmp_path, capsys):
    frames = synthetic_run(strides=30)
    parts = [frames[i::4] for i in range(4)]  # four interleaved slices
    names = [tmp_path / f"run.{k:03d}.log" for k in (0, 1, 100)] + [tmp_path / "run.log"]
    for name, chunk in zip(names, parts, strict=True):
        write_log(chunk, name)
    assert main(["decode", str(tmp_path / "run.log"), "-o", str(tmp_path / "all.csv")]) == 0
    capsys.readouterr()
    assert main(["decode", *map(str, names), "-o", str(tmp_path / "each.csv")]) == 0
    capsys.readouterr()
    assert (tmp_path / "all.csv").read_text() == (tmp_path / "each.csv").read_text()
    n_rows = len((tmp_path / "all.csv").read_text().splitlines()) - 1
    n_rej = len((tmp_path / "all.rejects.csv").read_text().splitlines()) - 1
    assert n_rows + n_rej >= len(frames)  # part 100 was not dropped by a 0* glob


def test_input_encoding_and_model_path_errors_name_the_file(tmp_path, capsys):
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + STRIDE_CSV.encode())
    assert main(["stride", "--in", str(bom), "--out", str(tmp_path / "o.csv")]) == 0
    capsys.readouterr()
    latin = tmp_path / "latin.csv"
    latin.write_bytes(STRIDE_CSV.encode() + b"1.6,1.3,1.95,\xe9\n")
    assert main(["stride", "--in", str(latin), "--out", str(tmp_path / "o2.csv")]) == 2
    _one_line_error(capsys, f"{latin} line 4: not UTF-8")
    other = tmp_path / "x.bin"
    other.write_bytes(b"\0")
    assert main(["estimate", "--model", str(other), "--in", str(bom),
                 "--out", str(tmp_path / "o3.csv")]) == 2
    _one_line_error(capsys, "x.bin: not a model card")


@pytest.mark.parametrize("argv", [
    ["estimate", "--in", "{dir}", "--out", "{tmp}/o.csv"],
    ["stride", "--in", "{dir}", "--out", "{tmp}/o.csv"],
    ["sil", "--scenario", "{dir}", "--no-node"],
    ["dataset", "--samples", "10", "--out", "{dir}", "--quiet"],
    ["decode", "{dir}", "-o", "{tmp}/o.csv"],
])
def test_a_folder_in_place_of_a_file_is_one_line_error(argv, tmp_path, capsys):
    folder = tmp_path / "a_folder"
    folder.mkdir()
    args = [a.format(dir=folder, tmp=tmp_path) for a in argv]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(folder) in err[0] and "Traceback" not in err[0]


@pytest.mark.parametrize("backend", ["float", "reference"])
def test_every_backend_names_file_and_line_and_never_writes_over_its_input(backend, tmp_path,
                                                                           capsys):
    src = tmp_path / "in.csv"
    src.write_text("t_flight,t_stance,phi_td,zeta_td\n1.0,0.5,2.0,0.9\n\n1e38,0.5,2.0,0.9\n")
    out = tmp_path / "out.csv"
    argv = ["estimate", "--model", "four_input", "--backend", backend, "--in", str(src)]
    assert main([*argv, "--out", str(out)]) == 2
    _one_line_error(capsys, f"{src}: line 4: t_flight = 1e+38")
    assert main([*argv, "--out", str(src)]) == 2
    _one_line_error(capsys, "is also an input")


@pytest.mark.parametrize("command", ["estimate", "stride"])
def test_a_field_over_the_csv_limit_is_one_line_error(command, tmp_path, capsys):
    header = "t_flight,t_stance,phi_td,zeta_td" if command == "estimate" else STRIDE_CSV[:21]
    src = tmp_path / "big.csv"
    src.write_text(f'{header}\n"{"1" * 140_000}",0.5,2.0,0.9\n')
    argv = [command, "--in", str(src), "--out", str(tmp_path / "o.csv")]
    if command == "estimate":
        argv[1:1] = ["--model", "four_input"]
    assert main(argv) == 2
    _one_line_error(capsys, "line 2: field larger than field limit")


def test_a_new_output_gets_the_usual_permissions(tmp_path, estimate_in):
    src, out = tmp_path / "in.csv", tmp_path / "new.csv"
    src.write_text(estimate_in)
    mask = os.umask(0o022)
    try:
        assert main(["estimate", "--in", str(src), "--out", str(out)]) == 0
    finally:
        os.umask(mask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o644  # as open() makes it, not mkstemp's 0600


def test_an_error_naming_a_hostile_file_name_stays_one_line(tmp_path, capsys):
    src = tmp_path / "in\x1e\x85\nx.csv"
    assert main(["estimate", "--in", str(src), "--out", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "\\x1e" in err and "\\n" in err
