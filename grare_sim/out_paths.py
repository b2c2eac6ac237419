"""Output paths checked before any work starts: a run or a render is never lost to a path that cannot
be written (empty, a file where a folder is meant or the reverse, a missing or read-only folder)."""

from __future__ import annotations

import os
from pathlib import Path

from grare_sim.errors import ConfigError


def _existing_ancestor(p: Path) -> Path:
    a = p.absolute()
    while not a.exists() and a != a.parent:
        a = a.parent
    return a


def _writable(p: Path) -> bool:
    return os.access(p, os.W_OK | os.X_OK)  # False on a read-only filesystem too (EROFS)


def _path(path, option: str, what: str) -> Path:
    if path is None or not str(path).strip():
        raise ConfigError(f"{option} is empty; name {what}")
    if "\0" in str(path):
        raise ConfigError(f"{option} {str(path)!r} holds a NUL character, which no path can; name {what}")
    p = Path(path)
    try:
        p.exists()
    except OSError as exc:  # a name too long, a loop of links
        raise ConfigError(f"{option} {str(path)[:80]!r} cannot be a path here ({exc.strerror}); name {what}") from None
    return p


def check_out_dir(path, option: str = "--out") -> Path:
    """``path`` as a folder that exists or can be made and written; else one ConfigError line."""
    p = _path(path, option, "a folder (a new one, or a run to resume)")
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{option} {p} is a file, not a folder; name a new folder or an existing run directory")
    a = _existing_ancestor(p)
    if not a.is_dir():
        raise ConfigError(f"{option} {p} cannot be made: {a} is a file, not a folder")
    if not _writable(a):
        raise ConfigError(f"{option} {p} cannot be written: {a} is read-only or not writable by this user; "
                          f"name a folder on a writable disk")
    return p


def check_out_file(path, option: str) -> Path:
    """``path`` as a file whose folder exists and is writable; else one ConfigError line."""
    p = _path(path, option, "a file")
    if p.is_dir():
        raise ConfigError(f"{option} {p} is a folder; name a file in it, e.g. {p / 'out.json'}")
    parent = p.absolute().parent
    if not parent.exists():
        raise ConfigError(f"{option} {p}: the folder {parent} does not exist; create it or name a file elsewhere")
    if not parent.is_dir():
        raise ConfigError(f"{option} {p}: {parent} is a file, not a folder")
    if not _writable(parent) or (p.exists() and not os.access(p, os.W_OK)):
        raise ConfigError(f"{option} {p} cannot be written: {parent} is read-only or not writable by this user")
    return p
