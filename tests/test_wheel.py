"""The wheel carries what an installed grare-sim needs: assets, suites, checkpoints, entry point."""

from __future__ import annotations

import json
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


def test_wheel_installed_in_a_fresh_venv_runs_an_episode(wheel, tmp_path):
    """pip-installed into a fresh venv (dependencies seen through a path file, not the checkout's
    editable install), run from outside the source tree: one smoke episode end to end."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-index", "--target", str(site),
                    str(wheel)], check=True, capture_output=True)
    # the dependencies from this interpreter's site-packages: a path line, so that its .pth files
    # (the checkout's editable install among them) are not run
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "zz_dependencies.pth").write_text("\n".join(sorted(deps)) + "\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    where = subprocess.run([str(py), "-c", "import grare_sim.paths as p; print(p.PACKAGE_DIR); print(p.ROOT)"],
                           cwd=tmp_path, env=env, capture_output=True, text=True)
    assert where.returncode == 0, where.stderr[-2000:]
    pkg, root = where.stdout.split()
    assert Path(pkg).is_relative_to(site) and root == str(Path(pkg) / "_data")
    run = tmp_path / "run"
    res = subprocess.run([str(py), "-m", "grare_sim.cli", "bench", "--suite", "smoke", "--scenes", "1",
                          "--orders", "detector", "--max-cycles", "1", "--workers", "1", "--out", str(run),
                          "--quiet"], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    episodes = [json.loads(line) for line in (run / "episodes.jsonl").read_text().splitlines()]
    assert len(episodes) == 1 and episodes[0]["cycles"] == 1 and episodes[0]["detector"] == "antipodal"


def test_data_root_prefers_a_checkout(tmp_path):
    pkg = tmp_path / "grare_sim"
    pkg.mkdir()
    assert _data_root(pkg) == pkg / "_data"
    (tmp_path / "assets" / "cell").mkdir(parents=True)
    (tmp_path / "assets" / "cell" / "cell.xml").write_text("<mujoco/>")
    assert _data_root(pkg) == tmp_path
