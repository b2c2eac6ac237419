"""The wheel carries what an installed grare-sim needs: assets, suites, checkpoints, entry point."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from grare_sim.paths import _data_root

REPO = Path(__file__).resolve().parents[1]
PARTS = ("pyproject.toml", "README.md", "grare_sim", "assets", "envs", "policies")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("src")
    for part in PARTS:  # a copy, so that the build leaves the checkout untouched
        p = REPO / part
        if p.is_dir():
            shutil.copytree(p, src / part, symlinks=True,
                            ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info"))
        else:
            shutil.copy2(p, src / part)
    out = tmp_path_factory.mktemp("dist")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                    "--no-cache-dir", str(src), "-w", str(out)], check=True, capture_output=True)
    (whl,) = out.glob("grare_sim-*.whl")
    return whl


def test_wheel_lists_data_and_entry_point(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    tracked = subprocess.run(["git", "-C", str(REPO), "ls-files", "assets", "envs", "policies"],
                             capture_output=True, text=True, check=True).stdout.split()
    missing = [f for f in tracked if f"grare_sim/_data/{f}" not in names]
    assert tracked and not missing, missing
    assert "grare_sim/py.typed" in names
    (ep,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
    assert "grare-sim = grare_sim.cli:main" in zipfile.ZipFile(wheel).read(ep).decode()


def test_installed_wheel_finds_its_data(wheel, tmp_path):
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    # -S: no site hooks, so the editable install of the checkout cannot shadow the wheel
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), sysconfig.get_paths()["purelib"]]))
    code = ("import grare_sim.paths as p, mujoco\n"
            "from grare_sim.sim.suites import load_suite\n"
            "from grare_sim.sim.cell import CELL_XML\n"
            "from grare_sim.rerank.checkpoint import default_checkpoint\n"
            "assert p.ROOT == p.PACKAGE_DIR / '_data', p.ROOT\n"
            "print(p.PACKAGE_DIR)\n"
            "print(load_suite('paper10').num_scenes)\n"
            "print(mujoco.MjModel.from_xml_path(str(CELL_XML)).nbody > 0)\n"
            "print(default_checkpoint('antipodal').is_file())\n")
    res = subprocess.run([sys.executable, "-S", "-c", code], cwd=tmp_path, env=env,
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-2000:]
    lines = res.stdout.split()
    assert Path(lines[0]).is_relative_to(site)
    assert lines[1:] == ["10", "True", "True"]


def test_data_root_prefers_a_checkout(tmp_path):
    pkg = tmp_path / "grare_sim"
    pkg.mkdir()
    assert _data_root(pkg) == pkg / "_data"
    (tmp_path / "assets" / "cell").mkdir(parents=True)
    (tmp_path / "assets" / "cell" / "cell.xml").write_text("<mujoco/>")
    assert _data_root(pkg) == tmp_path
