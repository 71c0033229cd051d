"""The package installs from a wheel, without the repository, and runs a lockstep trial, the plain-Python cell and
the dataset tools from another folder."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
from synthetic_bags import BagSpec, write_bag

REPO = Path(__file__).resolve().parents[2]


def _copy_sources(destination: Path) -> Path:
    """The working tree without what git ignores (no .venv, no build output): what a fresh clone would hold."""
    files = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=REPO,
                           check=True, capture_output=True).stdout
    for name in filter(None, files.decode().split("\0")):
        source = REPO / name
        if source.is_file():
            target = destination / name
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target)
    return destination


def _venv_on_top_of_this_one(path: Path) -> Path:
    """A new venv whose own site-packages come first, with this environment's dependencies behind them.

    Installing torch, MuJoCo and the ROS wheels again would take minutes and gigabytes; the
    dependencies are not under test, the package's own install is. The .pth runs ``addsitedir``
    so the dependencies' own .pth hooks (the ROS bootstrapper, cmeel) still run.
    """
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(path)], check=True)
    python = path / "bin" / "python"
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             check=True, capture_output=True, text=True).stdout.strip()
    ours = sysconfig.get_paths()["purelib"]
    Path(purelib, "zz_facet0_dependencies.pth").write_text(f"import site; site.addsitedir({ours!r})\n")
    return python


@pytest.mark.slow
@pytest.mark.timeout(540)  # a wheel built and a fresh venv installed: 221 s on this machine, idle, on 2026-12-20
def test_a_wheel_installed_into_a_fresh_venv_runs_the_cell_and_the_dataset_tools_from_another_folder(
        tmp_path: Path) -> None:
    sources = _copy_sources(tmp_path / "src")
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
                    "-w", str(wheels), str(sources)], check=True, timeout=300)
    python = _venv_on_top_of_this_one(tmp_path / "venv")
    wheel = next(wheels.glob("facet0_cell-*.whl"))
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--quiet", "--no-deps",
                    str(wheel)], check=True, timeout=300)
    shutil.rmtree(sources)  # nothing may come from a source tree
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    # The message definitions (share/*/msg) are this environment's, as the dependencies are.
    env = {**{k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "ROS_DOMAIN_ID")},
           "AMENT_PREFIX_PATH": sys.prefix}
    where = subprocess.run([str(python), "-c", "import facet0_ros, msg_schemas.share as s; "
                            "print(facet0_ros.__file__); print(s.params_dir()); print(s.contract_path())"],
                           cwd=elsewhere, env=env, check=True, capture_output=True, text=True).stdout.split()
    venv = str(tmp_path / "venv")
    assert all(line.startswith(venv) for line in where), where
    facet0 = tmp_path / "venv" / "bin" / "facet0"
    # A 5 s trial: the install is under test, not the trial's outcome (a whole RAM trial is 30 s of sim time).
    result = subprocess.run([str(facet0), "run", "--task", "ram", "--trials", "1", "--mode", "lockstep",
                             "--timeout", "5", "--json", "--runs-dir", str(elsewhere / "runs")],
                            cwd=elsewhere, env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads(result.stdout)
    assert summary["task"]["trials"] == 1 and "error" not in summary
    assert summary["trials"][0]["reason"] == "timeout"
    assert list((elsewhere / "runs").rglob("*.mcap")), "no bag was recorded"
    # The plain-Python loop and the dataset tools: the contract, the codecs and the params files from the install.
    check = subprocess.run([str(facet0), "cell", "check", "--task", "disk", "--trials", "1", "--json"],
                           cwd=elsewhere, env=env, capture_output=True, text=True, timeout=300)
    assert check.returncode == 0, check.stderr[-3000:]
    assert json.loads(check.stdout.splitlines()[0])["trials"] == 1
    bag = write_bag(elsewhere / "bags" / "ram_000001", BagSpec(seed=1))
    built = subprocess.run([str(facet0), "dataset", "build", str(bag.parent), "-o", str(elsewhere / "dataset"),
                            "--no-progress"], cwd=elsewhere, env=env, capture_output=True, text=True, timeout=120)
    assert built.returncode == 0, built.stderr[-3000:]
    shown = subprocess.run([str(facet0), "dataset", "info", str(elsewhere / "dataset")],
                           cwd=elsewhere, env=env, capture_output=True, text=True, timeout=120)
    assert shown.returncode == 0 and "1 episode(s)" in shown.stdout, shown.stderr[-3000:]
