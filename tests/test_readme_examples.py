"""Every Python block of the docs' "Extending grare-sim" page (docs/extending.md) runs as written, each in a fresh
process."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

PAGE = Path(__file__).resolve().parents[1] / "docs" / "extending.md"


def _blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", PAGE.read_text(), flags=re.S)


def test_the_page_has_the_four_examples():
    code = "\n".join(_blocks())
    for what in ("register_detector(", "register(\"widest\"", "load_suite(", "register_robot("):
        assert what in code, what


@pytest.mark.parametrize("index", range(len(_blocks())))
def test_readme_example_runs(index, tmp_path):
    env = dict(os.environ, MUJOCO_GL="egl", OMP_NUM_THREADS="1")
    res = subprocess.run([sys.executable, "-c", _blocks()[index]], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
