"""Where assets/, envs/, policies/ and the user cache live."""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
ROOT = PACKAGE_DIR.parent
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
