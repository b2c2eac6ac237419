"""README's figures are generated from results/ and cannot drift from them."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_readme_figures_match_the_stored_results():
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "readme_figures.py"), "--check"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    text = (ROOT / "README.md").read_text()
    block = text.split("<!-- figures:begin")[1].split("<!-- figures:end -->")[0]
    assert "missing" not in block  # every table has its stored results
