"""The docs' Results page is generated from results/ and cannot drift from the stored runs."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_docs_results_page_matches_the_stored_results():
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "docs_results.py"), "--check"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    text = (ROOT / "docs" / "results.md").read_text()
    block = text.split("<!-- results:begin")[1].split("<!-- results:end -->")[0]
    assert "missing" not in block  # every section has its stored results


def test_every_stored_run_is_on_the_page():
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import readme_figures
    finally:
        sys.path.pop(0)
    shown = {name for names, _ in readme_figures.BENCH + readme_figures.PAIRED for name in names}
    stored = {p.name for p in (ROOT / "results" / "bench").iterdir() if p.is_dir()}
    assert stored <= shown, f"stored runs on no page: {sorted(stored - shown)}"
