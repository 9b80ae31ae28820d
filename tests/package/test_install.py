"""The package as a user installs it: one `slipsense` import package, its data files, and a SIL run
from the installed copy (not the checkout) given the node's path."""

from __future__ import annotations

import os
import random
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from slipsense.binaries import source_root

ROOT = source_root()
GROUP = "ff15::5:1"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    res = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(out), str(ROOT)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    (whl,) = out.glob("slipsense-*.whl")
    return whl


@pytest.fixture(scope="module")
def installed(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel installed into a folder of its own (the venv supplies the dependencies)."""
    site = tmp_path_factory.mktemp("site")
    res = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target",
                          str(site), str(wheel)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    return site


def _run(site: Path, *args: str, cwd: Path, env: dict[str, str] | None = None,
         timeout: float = 120) -> subprocess.CompletedProcess[str]:
    full = {**os.environ, "PYTHONPATH": str(site), **(env or {})}
    full.pop("SLIPSENSE_BUILD_DIR", None)
    return subprocess.run([sys.executable, *args], cwd=cwd, env=full, capture_output=True,
                          text=True, timeout=timeout)


def test_wheel_holds_one_package_with_its_data(wheel: Path) -> None:
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"slipsense"}, tops
    for want in ("slipsense/py.typed", "slipsense/host/protocol/slipsense.dbc",
                 "slipsense/hil_sim/sil/scenarios/default.toml",
                 "slipsense/model_export/models/default.json",
                 "slipsense/model_export/models/default.npz"):
        assert want in names, want
    # every package folder of the checkout is in the wheel
    for part in ("hil_sim", "model_export", "host"):
        for init in (ROOT / part).rglob("__init__.py"):
            rel = init.relative_to(ROOT).as_posix()
            assert f"slipsense/{rel}" in names, rel


def test_installed_package_imports_and_reports_its_version(installed: Path, tmp_path: Path) -> None:
    res = _run(installed, "-c", "import slipsense, slipsense.host.protocol as p; "
               "print(slipsense.__file__); print(p.DBC_PATH.is_file())", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    file, dbc_ok = res.stdout.split()
    assert Path(file).is_relative_to(installed) and dbc_ok == "True"
    for generic in ("host", "hil_sim", "model_export"):
        res = _run(installed, "-c", f"import {generic}", cwd=tmp_path)
        assert res.returncode != 0 and "ModuleNotFoundError" in res.stderr, generic
    res = _run(installed, "-m", "slipsense", "--version", cwd=tmp_path)
    assert res.returncode == 0 and res.stdout.startswith("slipsense "), res.stdout + res.stderr


def test_installed_package_runs_the_sil_given_the_node(installed: Path, tmp_path: Path,
                                                      node_binary: Path) -> None:
    spec = f"udp_multicast:[{GROUP}]:{random.randint(20000, 60000)}"
    res = _run(installed, "-m", "slipsense", "sil", "--bus", spec, "--strides", "8", "--quiet",
               "--node", str(node_binary), cwd=tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "result: OK" in res.stdout
    # without a node path or build folder the installed package says what it needs
    res = _run(installed, "-m", "slipsense", "sil", "--bus", spec, "--strides", "8", "--quiet",
               cwd=tmp_path)
    assert res.returncode == 2 and "SLIPSENSE_BUILD_DIR" in res.stderr, res.stdout + res.stderr


def test_a_command_without_torch_says_what_it_needs(installed: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "no_torch"
    blocker.mkdir()
    (blocker / "torch.py").write_text("raise ModuleNotFoundError(\"No module named 'torch'\", "
                                      "name='torch')\n")
    csv = tmp_path / "in.csv"
    csv.write_text("t_flight,t_stance,phi_td,zeta_td\n1.0,0.5,2.0,0.9\n")
    res = _run(installed, "-m", "slipsense", "estimate", "--model", "four_input", "--in",
               str(csv), "--out", str(tmp_path / "o.csv"), cwd=tmp_path,
               env={"PYTHONPATH": f"{blocker}{os.pathsep}{installed}"})
    assert res.returncode == 2, res.stderr
    assert "needs torch" in res.stderr and "Traceback" not in res.stderr
