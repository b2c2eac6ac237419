"""``grare-sim weights list|fetch|import``: the published weights of ``gn``, ``sbg`` and ``eg``."""

from __future__ import annotations

import json
import urllib.parse

from grare_sim.detectors import weights_store as S
from grare_sim.detectors.upstream_weights import manifest_path, read_manifest, weights_dir
from grare_sim.errors import ConfigError, StorageError


def add_parser(sub) -> None:
    """The ``weights`` subcommand and its three actions."""
    p = sub.add_parser("weights", help="published weights of gn, sbg, eg: list them, fetch one (download, verify, "
                       "install) or import a file you already have")
    acts = p.add_subparsers(dest="weights_action", metavar="ACTION")
    p.set_defaults(func=lambda args: p.print_help() or 0)

    ls = acts.add_parser("list", help="each detector's variants: the published file, its official link, whether "
                         "it is installed (path, size, recorded SHA-256)")
    ls.add_argument("--json", action="store_true", help="print the list as JSON")
    ls.set_defaults(func=cmd_list)

    f = acts.add_parser("fetch", help="download a published file from its official link (resumable), load it "
                        "strictly into the detector's network, then install it and record its size and SHA-256")
    f.add_argument("detector", choices=S.DETECTORS, help="which detector's weights")
    f.add_argument("--variant", default="realsense", help="realsense (default) or kinect")
    f.add_argument("--url", default=None, help=f"download from this URL instead (default: ${S.URL_ENV}/"
                   "<detector>/<file> when set, else the official link)")
    f.add_argument("--force", action="store_true", help="download again and record the new file's checksum, "
                   "even if one is installed or recorded")
    f.add_argument("--quiet", action="store_true", help="no progress bar")
    f.set_defaults(func=cmd_fetch)

    i = acts.add_parser("import", help="load a file you already have strictly into the detector's network, then "
                        "copy it into the weights folder and record its size and SHA-256")
    i.add_argument("path", help="the checkpoint file (any name; it is installed under the published name)")
    i.add_argument("--detector", required=True, choices=S.DETECTORS, help="which detector's weights")
    i.add_argument("--variant", default="realsense", help="realsense (default) or kinect")
    i.add_argument("--force", action="store_true", help="replace a file recorded with another checksum")
    i.set_defaults(func=cmd_import)


def _size(n: int) -> str:
    return f"{n / 1e6:.1f} MB" if n >= 100_000 else f"{n} bytes"


def _opt(variant: str) -> str:
    return "" if variant == "realsense" else f" --variant {variant}"


def _row(e: dict) -> list:
    det, var = e["detector"], e["variant"]
    lines = [f"{det:<4}{var:<11}{e['file']}"]
    if e["url"]:
        where = " (Google Drive file)" if "drive.google.com" in e["url"] else ""
        lines.append(f"    official   {e['url']}{where}")
    else:
        lines.append(f"    official   {e['by_hand']} (a Google Drive folder, no direct link: download {e['file']} "
                     f"by hand, then grare-sim weights import FILE --detector {det}{_opt(var)})")
    if not e["installed"]:
        how = f"grare-sim weights fetch {det}{_opt(var)}" if e["url"] else \
            f"grare-sim weights import FILE --detector {det}{_opt(var)}"
        lines.append(f"    installed  no ({how})")
        return lines
    lines.append(f"    installed  {e['path']}, {_size(e['size'])}")
    if e["sha256"] is None:
        lines.append(f"    sha256     not recorded (grare-sim weights import {e['path']} --detector {det}"
                     f"{_opt(var)} records it)")
    elif e["recorded_size"] != e["size"]:
        lines.append(f"    sha256     {e['sha256']} recorded for {e['recorded_size']} bytes: the file has changed "
                     f"since; fetch it again with --force or import the right one")
    else:
        lines.append(f"    sha256     {e['sha256']}")
    return lines


def cmd_list(args) -> int:
    rows = S.entries()
    if args.json:
        print(json.dumps({"weights_dir": str(weights_dir()), "manifest": str(manifest_path()), "files": rows},
                         indent=1))
        return 0
    print(f"weights folder: {weights_dir()} (under the user cache; GRARE_SIM_CACHE moves it)")
    for e in rows:
        print("\n".join(_row(e)))
    return 0


def _describe(detector: str, path) -> str:
    rec = read_manifest().get(f"{detector}/{path.name}") or {}
    return f"{path} ({_size(path.stat().st_size)}, sha256 {rec.get('sha256')})"


def _os_error(exc: OSError) -> str:
    """One line for a file that cannot be read or written (a read-only weights folder, a full disk)."""
    return f"{exc.filename or weights_dir()}: {exc.strerror or exc}; nothing installed"


def cmd_fetch(args) -> int:
    if args.url is not None:
        scheme = urllib.parse.urlsplit(args.url).scheme
        if scheme not in ("http", "https", "file"):
            raise ConfigError(f"--url must be an http, https or file URL, got {args.url!r}")
    had = S.installed_path(args.detector, args.variant).is_file()
    try:
        path = S.fetch(args.detector, args.variant, url=args.url, force=args.force, progress=not args.quiet)
    except OSError as exc:  # the weights folder cannot be written
        raise StorageError(_os_error(exc)) from exc
    verb = "already installed" if had and not args.force else "installed"
    print(f"{args.detector} {args.variant}: {verb} {_describe(args.detector, path)}")
    return 0


def cmd_import(args) -> int:
    try:
        path = S.import_file(args.path, args.detector, args.variant, force=args.force)
    except OSError as exc:
        raise StorageError(_os_error(exc)) from exc
    print(f"{args.detector} {args.variant}: installed {_describe(args.detector, path)}")
    return 0
