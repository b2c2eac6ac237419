"""Installing the published weights of ``gn``, ``sbg`` and ``eg``: download, import, checksums.

Every file goes to ``weights_dir(detector) / <published name>``
(:func:`~grare_sim.detectors.upstream_weights.weights_dir`) only after the
detector's own network was built and the file loaded into it strictly, so a
wrong or truncated file is refused before anything is installed. A download
is written to ``<name>.part`` beside it and resumed with an HTTP Range request
(started again from zero when the server ignores the range), then renamed into
place. The size and SHA-256 of each installed file are recorded in the weights
folder's ``manifest.json`` the first time and compared on every later fetch,
import and load of the same file.

``GRARE_SIM_WEIGHTS_URL`` (a mirror: ``<base>/<detector>/<file>``) or an
explicit ``url`` replace the official links.
"""

from __future__ import annotations

import datetime
import html.parser
import http.client
import json
import os
import re
import shutil
import sys
import urllib.parse
import urllib.request
from pathlib import Path
from urllib.error import HTTPError, URLError

from ..errors import CheckpointError, ConfigError, DetectorError, unknown
from . import upstream_weights as W
from .upstream import PublishedNetDetector

#: The detectors whose published weights this installs.
DETECTORS = ("eg", "gn", "sbg")
#: Environment variable naming a mirror of the files (``<base>/<detector>/<file>``).
URL_ENV = "GRARE_SIM_WEIGHTS_URL"
CHUNK = 1 << 16


def detector_class(detector: str) -> type[PublishedNetDetector]:
    """The detector class (its ``weights``, ``build`` and ``load``) of a registry name."""
    from . import eg, gn, sbg

    classes: dict[str, type[PublishedNetDetector]] = {"eg": eg.EGDetector, "gn": gn.GNDetector,
                                                      "sbg": sbg.SBGDetector}
    if detector not in classes:
        raise unknown("detector with published weights", detector, DETECTORS)
    return classes[detector]


def published(detector: str) -> W.PublishedWeights:
    """The :class:`PublishedWeights` of ``detector``."""
    return detector_class(detector).weights


def _file_name(detector: str, variant: str) -> str:
    files = published(detector).files
    if variant not in files:
        raise ConfigError(f"unknown {detector} weights variant {variant!r}; valid choices: {', '.join(sorted(files))}")
    return files[variant]


def installed_path(detector: str, variant: str = "realsense") -> Path:
    """Where the file of ``detector`` / ``variant`` is installed (it may not exist)."""
    return W.weights_dir(detector) / _file_name(detector, variant)


def verify(detector: str, path: str | os.PathLike) -> None:
    """Build the detector's network and load ``path`` into it strictly (every tensor used, every one filled).

    Raises:
        CheckpointError: not a torch file, no state dict, or a layout that does not match (one line).
    """
    cls = detector_class(detector)
    probe = cls.__new__(cls)  # build() and load() read only class attributes
    probe.load(probe.build(), str(path))


def _record(detector: str, fname: str, path: Path, source: str) -> dict:
    rec = {"size": path.stat().st_size, "sha256": W.sha256_file(path), "source": source,
           "recorded": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
    manifest = W.read_manifest()
    manifest[f"{detector}/{fname}"] = rec
    target = W.manifest_path()
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, target)
    return rec


def _checked(detector: str, fname: str, path: Path, what: str, force: bool) -> None:
    """The record check (skipped with ``force``), then the strict load; the message says nothing was installed."""
    if not force:
        W.check_recorded(path, detector, fname, what)
    try:
        verify(detector, path)
    except CheckpointError as exc:
        raise CheckpointError(f"refusing to {what} {path} as {detector}/{fname} (nothing installed): {exc}") from None


# --- download ---------------------------------------------------------------------------------------------

def drive_direct(url: str) -> str:
    """A Google Drive file link (``/file/d/<id>/view``, ``open?id=``) as its direct-download link; others unchanged."""
    parts = urllib.parse.urlsplit(url)
    if parts.netloc not in ("drive.google.com", "docs.google.com"):
        return url
    m = re.search(r"/file/d/([\w-]+)", parts.path)
    file_id = m.group(1) if m else urllib.parse.parse_qs(parts.query).get("id", [None])[0]
    if not file_id:
        return url
    return f"https://drive.usercontent.google.com/download?id={file_id}&export=download&confirm=t"


def source_url(detector: str, variant: str = "realsense", url: str | None = None) -> str | None:
    """Where ``fetch`` downloads from: ``url``, else ``$GRARE_SIM_WEIGHTS_URL/<detector>/<file>``, else the
    official link (None where the files are fetched by hand)."""
    fname = _file_name(detector, variant)
    if url:
        return url
    base = os.environ.get(URL_ENV, "").strip()
    if base:
        return f"{base.rstrip('/')}/{detector}/{urllib.parse.quote(fname)}"
    official = W.official_url(detector, variant)
    return drive_direct(official) if official else None


class _Form(html.parser.HTMLParser):
    """The first form of a page: its action and its inputs (Google Drive's "download anyway" page)."""

    def __init__(self):
        super().__init__()
        self.action, self.fields, self._in = None, {}, False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "form" and self.action is None:
            self.action, self._in = a.get("action") or "", True
        elif tag == "input" and self._in and a.get("name"):
            self.fields[a["name"]] = a.get("value") or ""

    def handle_endtag(self, tag):
        if tag == "form":
            self._in = False


class _Page(Exception):
    def __init__(self, url: str, body: bytes):
        self.url, self.body = url, body


class _Cut(Exception):
    def __init__(self, have: int, total: int | None, why: str):
        self.have, self.total, self.why = have, total, why


def _form_link(page: _Page) -> str | None:
    form = _Form()
    form.feed(page.body.decode("utf-8", "replace"))
    if form.action is None:
        return None
    action = urllib.parse.urljoin(page.url, form.action)
    return f"{action}{'&' if '?' in action else '?'}{urllib.parse.urlencode(form.fields)}" if form.fields else action


def _total(resp, start: int) -> int | None:
    rng = resp.headers.get("Content-Range", "")
    m = re.match(r"bytes (\d+)-\d+/(\d+)", rng)
    if m:
        if int(m.group(1)) != start:
            return None
        return int(m.group(2))
    length = resp.headers.get("Content-Length")
    return int(length) + start if length and length.isdigit() else None


def _user_agent() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"grare-sim/{version('grare-sim')}"
    except PackageNotFoundError:
        return "grare-sim"


def _get_once(url: str, part: Path, progress: bool, timeout: float, by_hand: str) -> None:
    from tqdm import tqdm

    start = part.stat().st_size if part.exists() else 0
    headers = {"User-Agent": _user_agent()}
    if start:
        headers["Range"] = f"bytes={start}-"
    try:
        resp = urllib.request.urlopen(urllib.request.Request(url, headers=headers), timeout=timeout)
    except HTTPError as exc:
        if exc.code == 416 and start:  # the range starts at or past the end: start again from zero
            part.unlink()
            return _get_once(url, part, progress, timeout, by_hand)
        raise DetectorError(f"downloading {url} failed: HTTP {exc.code} {exc.reason}; {by_hand}") from None
    except (URLError, OSError) as exc:
        why = str(getattr(exc, "reason", exc)).replace("\n", " ")
        raise DetectorError(f"cannot reach {urllib.parse.urlsplit(url).netloc or url} ({why}); {by_hand}") from None
    with resp:
        if resp.headers.get_content_type() == "text/html":
            raise _Page(resp.geturl(), resp.read(1 << 20))
        if resp.status == 206 and _total(resp, start) is None:  # another range than asked for
            part.unlink()
            raise _Cut(0, None, "the server answered another range")
        if resp.status != 206:  # the server ignored the range: start again from zero
            start = 0
        total = _total(resp, start)
        with open(part, "ab" if start else "wb") as fh, tqdm(
                total=total, initial=start, unit="B", unit_scale=True, unit_divisor=1024, file=sys.stderr,
                desc=part.name[: -len(".part")], disable=not progress, leave=False) as bar:
            while True:
                try:
                    chunk = resp.read(CHUNK)
                except (OSError, ValueError, http.client.HTTPException) as exc:  # reset, timeout, IncompleteRead
                    fh.flush()
                    raise _Cut(fh.tell(), total, type(exc).__name__) from None
                if not chunk:
                    break
                fh.write(chunk)
                bar.update(len(chunk))
            have = fh.tell()
    if total is not None and have != total:
        if have > total:
            part.unlink()
        raise _Cut(have, total, "the connection closed early")


def download(url: str, part: Path, *, progress: bool = True, retries: int = 3, timeout: float = 60.0,
             by_hand: str = "") -> None:
    """Download ``url`` to ``part``, resuming what ``part`` already holds; ``retries`` resumes after a cut.

    Raises:
        DetectorError: the host cannot be reached, an HTTP error, a web page instead of the file, or the
            transfer was cut more than ``retries`` times (``part`` is kept: the next call resumes it).
    """
    followed = False
    cuts = 0
    while True:
        try:
            _get_once(url, part, progress, timeout, by_hand)
            return
        except _Cut as cut:
            cuts += 1
            if cuts > retries:
                size = f"{cut.have} of {cut.total}" if cut.total else f"{cut.have}"
                raise DetectorError(f"download of {url} stopped at {size} bytes ({cut.why}); run the same command "
                                    f"again to resume {part}") from None
        except _Page as page:
            link = None if followed else _form_link(page)
            if link is None:
                raise DetectorError(f"{url} gave a web page instead of the file (a Google Drive quota or "
                                    f"confirmation page?); {by_hand}") from None
            url, followed = link, True


def _by_hand(detector: str, variant: str) -> str:
    fname = _file_name(detector, variant)
    page = W.official_url(detector, variant) or W.BY_HAND.get(detector) or published(detector).page
    opt = "" if variant == "realsense" else f" --variant {variant}"
    return (f"download {fname} by hand from {page} and run grare-sim weights import FILE --detector "
            f"{detector}{opt}")


def fetch(detector: str, variant: str = "realsense", *, url: str | None = None, force: bool = False,
          progress: bool = True, retries: int = 3, timeout: float = 60.0) -> Path:
    """Download, verify and install one published file; the installed path.

    An installed file that matches its record is kept (no download); one
    without a record is verified and recorded. With ``force`` a new download
    replaces the file and its record.

    Raises:
        ConfigError: unknown detector or variant.
        DetectorError: no way to download it (fetched by hand), or the download failed (one line naming
            ``grare-sim weights import``).
        CheckpointError: the file differs from its record, or does not load strictly.
    """
    fname = _file_name(detector, variant)
    dest = installed_path(detector, variant)
    if dest.is_file() and not force:
        if W.check_recorded(dest, detector, fname, "use") is None:  # put there by hand: verify, then record
            try:
                verify(detector, dest)
            except CheckpointError as exc:
                raise CheckpointError(f"{dest} is in the weights folder but is no {detector} checkpoint ({exc}); "
                                      f"delete it, or run grare-sim weights fetch {detector}"
                                      f"{'' if variant == 'realsense' else ' --variant ' + variant} --force") from None
            _record(detector, fname, dest, "found in the weights folder")
        return dest
    src = source_url(detector, variant, url)
    if src is None:
        raise DetectorError(f"{detector} weights are published in a Google Drive folder, which cannot be "
                            f"downloaded directly; {_by_hand(detector, variant)}")
    dest.parent.mkdir(parents=True, exist_ok=True)
    part = dest.with_name(fname + ".part")
    download(src, part, progress=progress, retries=retries, timeout=timeout, by_hand=_by_hand(detector, variant))
    try:
        _checked(detector, fname, part, "install", force)
    except CheckpointError:
        part.unlink(missing_ok=True)  # a wrong file is not resumed
        raise
    os.replace(part, dest)
    _record(detector, fname, dest, src)
    return dest


def import_file(path: str | os.PathLike, detector: str, variant: str = "realsense", *, force: bool = False) -> Path:
    """Verify a file the user already has and copy it into the weights folder; the installed path.

    Raises:
        ConfigError: unknown detector or variant, or no such file.
        CheckpointError: it differs from the file recorded before (unless ``force``), or does not load strictly.
    """
    fname = _file_name(detector, variant)
    src = Path(path).expanduser()
    if not src.is_file():
        raise ConfigError(f"grare-sim weights import: {str(src)!r} is not a file")
    _checked(detector, fname, src, "import", force)
    dest = installed_path(detector, variant)
    dest.parent.mkdir(parents=True, exist_ok=True)
    if not (dest.exists() and os.path.samefile(src, dest)):
        tmp = dest.with_name(f".{fname}.{os.getpid()}.import")
        try:
            shutil.copyfile(src, tmp)
            os.replace(tmp, dest)
        finally:
            tmp.unlink(missing_ok=True)
    _record(detector, fname, dest, f"imported from {src.resolve()}")
    return dest


def entries() -> list:
    """One dict per detector and variant: file, official link (or the page to fetch it by hand), where it is
    installed, its size and recorded SHA-256."""
    manifest = W.read_manifest()
    out = []
    for det in DETECTORS:
        for variant, fname in published(det).files.items():
            path = installed_path(det, variant)
            rec = manifest.get(f"{det}/{fname}") or {}
            size = path.stat().st_size if path.is_file() else None
            out.append({"detector": det, "variant": variant, "file": fname,
                        "url": W.official_url(det, variant), "by_hand": W.BY_HAND.get(det),
                        "installed": size is not None, "path": str(path), "size": size,
                        "sha256": rec.get("sha256"), "recorded_size": rec.get("size")})
    return out
