"""What a result was computed with: package versions, GL backend, SIMD level, the lock.

Every record that carries figures (a bench run's ``config.json``, eval's JSON,
the probe's results, model cards) stores :func:`environment`. Two records whose
environments differ in a field of :func:`differences` are different instruments:
``report`` does not pool them and a run directory does not resume under another.
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import re
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, cast

from grare_sim.paths import ROOT

if TYPE_CHECKING:
    from importlib.machinery import ModuleSpec

#: Distributions whose version can change a figure (physics, meshes, geometry, IK, planning, images, models).
RESULT_PACKAGES = ("mujoco", "numpy", "scipy", "trimesh", "manifold3d", "coacd", "mink", "daqp", "qpsolvers",
                   "ompl", "opencv-python-headless", "torch", "gymnasium")
LOCK_FILE = ROOT / "requirements.lock"


@functools.cache  # read once a process: a cache key asks for it on every object lookup
def version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def numpy_simd() -> str:
    """The highest SIMD target numpy dispatches to here (``NPY_DISABLE_CPU_FEATURES`` counted)."""
    from numpy._core._multiarray_umath import __cpu_baseline__, __cpu_dispatch__, __cpu_features__

    found = [t for t in __cpu_dispatch__ if __cpu_features__.get(t)]
    return (found or list(__cpu_baseline__) or ["none"])[-1]


def torch_simd() -> str:
    """torch's CPU capability (``ATEN_CPU_CAPABILITY`` counted): DEFAULT, AVX2, AVX512, ..."""
    import torch

    return str(torch.backends.cpu.get_cpu_capability())


def lock_hash(path: Path = LOCK_FILE) -> str | None:
    """First 12 hex digits of the lock file's SHA-256 (None outside a checkout that has one)."""
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()[:12]
    except OSError:
        return None


@functools.lru_cache(maxsize=1)
def environment() -> dict:
    """The environment of this process, as records store it (JSON-ready)."""
    return {
        "python": platform.python_version(),
        "packages": {d: version(d) for d in RESULT_PACKAGES},
        "gl": os.environ.get("MUJOCO_GL"),
        "simd": {"numpy": numpy_simd(), "torch": torch_simd(),
                 "openblas_coretype": os.environ.get("OPENBLAS_CORETYPE")},
        "machine": platform.machine(),
        "lock": lock_hash(),
    }


def _flat(env: dict) -> dict:
    out = {}
    for k, v in (env or {}).items():
        if isinstance(v, dict):
            out.update({f"{k2}" if k == "packages" else f"{k}.{k2}": v2 for k2, v2 in v.items()})
        else:
            out[k] = v
    return out


def differences(a: dict | None, b: dict | None) -> list[str]:
    """``name A / B`` for every field in which two stored environments differ (missing counts)."""
    fa, fb = _flat(a or {}), _flat(b or {})
    return [f"{k} {fa.get(k)} / {fb.get(k)}" for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)]


_PIN = re.compile(r"^([A-Za-z0-9_.\-]+)(\[[^\]]*\])?==([^\s;\\]+)")


def locked_versions(path: Path = LOCK_FILE) -> dict:
    """Distribution -> version pinned by the lock file (names normalised as pip does)."""
    pins = {}
    for line in path.read_text().splitlines():
        m = _PIN.match(line.strip())
        if m:
            pins[_norm(m.group(1))] = m.group(3)
    return pins


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def lock_mismatches(path: Path = LOCK_FILE) -> list[str]:
    """``name installed / locked`` for every locked distribution installed at another version here."""
    out = []
    for name, want in sorted(locked_versions(path).items()):
        have = version(name)
        if have != want:
            out.append(f"{name} {have or 'missing'} / {want}")
    return out


@functools.cache
def code_digest(*names: str) -> str:
    """Hash of the code of ``names`` (``package.module`` or ``package.module:function``), comments and
    docstrings left out.

    A cache keyed by it is rebuilt when the code that builds its entries changes, not when a comment does.
    """
    import ast
    import importlib
    import importlib.util
    import inspect
    import textwrap

    h = hashlib.sha256()
    for name in names:
        mod, _, func = name.partition(":")
        src = inspect.getsource(getattr(importlib.import_module(mod), func)) if func else \
            Path(cast(str, cast("ModuleSpec", importlib.util.find_spec(mod)).origin)).read_text()  # named modules exist
        tree = ast.parse(textwrap.dedent(src))
        for node in ast.walk(tree):
            body = getattr(node, "body", None)
            if (isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and body
                    and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
                    and isinstance(body[0].value.value, str)):
                node.body = body[1:] or [ast.Pass()]
        h.update(name.encode() + ast.dump(tree).encode())
    return h.hexdigest()[:16]


def versions(*dists: str) -> dict:
    return {d: version(d) for d in dists}
