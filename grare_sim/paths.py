"""Where assets/, envs/, policies/ and the user cache live."""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent


def _data_root(package_dir: Path) -> Path:
    """The folder holding assets/, envs/ and policies/.

    A source checkout (an editable install) keeps them at the top of the repository; an
    installed wheel carries them inside the package, in ``grare_sim/_data``.
    """
    checkout = package_dir.parent
    if (checkout / "assets" / "cell" / "cell.xml").is_file():
        return checkout
    return package_dir / "_data"


ROOT = _data_root(PACKAGE_DIR)
ASSETS = ROOT / "assets"
SUITES = ROOT / "envs"
POLICIES = ROOT / "policies"


def cache_dir() -> Path:
    """User cache for built assets (coacd parts, simplified meshes).

    ``GRARE_SIM_CACHE`` overrides; otherwise ``$XDG_CACHE_HOME/grare-sim``.
    """
    env = os.environ.get("GRARE_SIM_CACHE")
    if env:
        path = Path(env)
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
        path = base / "grare-sim"
    path.mkdir(parents=True, exist_ok=True)
    return path
