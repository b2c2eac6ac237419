"""``grare-sim weights list|fetch|import`` against a local HTTP server: resume, checksums, strict verification.

Nothing leaves 127.0.0.1; the user cache is a temporary folder.
"""

import hashlib
import json
import re
import shutil
import socket
import threading
import urllib.parse
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
import torch

from grare_sim import cli
from grare_sim.detectors import gn as GN
from grare_sim.detectors import upstream_weights as U
from grare_sim.detectors import weights_store as S
from grare_sim.detectors.base import make_detector
from grare_sim.errors import CheckpointError, DetectorError

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("GRARE_SIM_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv(S.URL_ENV, raising=False)
    return tmp_path / "cache"


def _save(state, path):
    torch.save({"epoch": 3, "model_state_dict": state}, path)
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A gn checkpoint in the published layout (fixed seed), and an sbg one under the same name (a wrong file)."""
    from grare_sim.nets.graspnet import GraspNet
    from grare_sim.nets.sbg import SBG

    d = tmp_path_factory.mktemp("weights-src")
    torch.manual_seed(0)
    good = _save(GraspNet().state_dict(), d / "checkpoint-rs.tar")
    torch.manual_seed(1)
    wrong = _save(SBG().state_dict(), d / "sbg-checkpoint-rs.tar")
    junk = d / "junk.tar"
    junk.write_bytes(b"not a checkpoint\n" * 100)
    return {"good": good, "wrong": wrong, "junk": junk}


class Server:
    """Serves ``routes`` (path -> (content type, bytes)); mode "range", "norange" or "drop" (cut ``drops`` times)."""

    def __init__(self, routes, mode="range", drops=0):
        self.routes, self.mode, self.drops, self.requests = dict(routes), mode, drops, []
        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), self._handler())
        self.httpd.daemon_threads = True
        self.base = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def _handler(self):
        srv = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_GET(self):
                rng = self.headers.get("Range")
                srv.requests.append((self.path, rng))
                route = srv.routes.get(urllib.parse.urlsplit(self.path).path)
                if route is None:
                    self.send_error(404)
                    return
                ctype, body = route
                start = 0
                if rng and srv.mode != "norange":
                    start = int(re.fullmatch(r"bytes=(\d+)-", rng).group(1))
                    if start >= len(body):
                        self.send_response(416)
                        self.send_header("Content-Range", f"bytes */{len(body)}")
                        self.send_header("Content-Length", "0")
                        self.end_headers()
                        return
                    self.send_response(206)
                    self.send_header("Content-Range", f"bytes {start}-{len(body) - 1}/{len(body)}")
                else:
                    self.send_response(200)
                rest = body[start:]
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(rest)))
                self.end_headers()
                if srv.mode == "drop" and srv.drops > 0:
                    srv.drops -= 1
                    self.wfile.write(rest[: len(rest) // 2])
                    self.wfile.flush()
                    self.close_connection = True
                    return
                self.wfile.write(rest)

        return Handler

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def serve(monkeypatch):
    servers = []

    def start(routes, mode="range", drops=0, env=True):
        srv = Server(routes, mode, drops)
        servers.append(srv)
        if env:
            monkeypatch.setenv(S.URL_ENV, srv.base)
        return srv

    yield start
    for srv in servers:
        srv.close()


def _gn(body):
    return {"/gn/checkpoint-rs.tar": ("application/octet-stream", body)}


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _err_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("grare-sim: error: "), err
    return err


def test_fetch_verifies_installs_and_records(files, serve, cache):
    body = files["good"].read_bytes()
    srv = serve(_gn(body))
    path = S.fetch("gn", progress=False)
    assert path == cache / "weights" / "gn" / "checkpoint-rs.tar" and path.read_bytes() == body
    assert not list(path.parent.glob("*.part"))
    rec = json.loads((cache / "weights" / "manifest.json").read_text())["gn/checkpoint-rs.tar"]
    assert rec["size"] == len(body) and rec["sha256"] == hashlib.sha256(body).hexdigest()
    assert rec["source"] == f"{srv.base}/gn/checkpoint-rs.tar"
    assert U.resolve_checkpoint(GN.WEIGHTS) == path  # the record matches: loads
    n = len(srv.requests)
    assert S.fetch("gn", progress=False) == path and len(srv.requests) == n  # installed: nothing downloaded


def test_the_command_shows_progress_on_stderr_and_the_result_on_stdout(files, serve, cache, capsys):
    body = files["good"].read_bytes()
    serve({"/gn/checkpoint-kn.tar": ("application/octet-stream", body)})
    assert cli.main(["weights", "fetch", "gn", "--variant", "kinect"]) == 0
    cap = capsys.readouterr()
    dest = cache / "weights" / "gn" / "checkpoint-kn.tar"
    assert re.search(r"checkpoint-kn\.tar: +\d+%\|", cap.err)  # tqdm's bar
    assert cap.out.strip() == (f"gn kinect: installed {dest} ({len(body) / 1e6:.1f} MB, sha256 "
                               f"{hashlib.sha256(body).hexdigest()})")
    assert cli.main(["weights", "fetch", "gn", "--variant", "kinect", "--quiet"]) == 0
    cap = capsys.readouterr()
    assert cap.err == "" and "already installed" in cap.out


def test_a_cut_download_resumes_from_the_part_file(files, serve, cache):
    body = files["good"].read_bytes()
    srv = serve(_gn(body), mode="drop", drops=1)
    with pytest.raises(DetectorError, match="run the same command again to resume") as err:
        S.fetch("gn", progress=False, retries=0)
    assert "\n" not in str(err.value)
    part = cache / "weights" / "gn" / "checkpoint-rs.tar.part"
    half = part.stat().st_size
    assert 0 < half < len(body) and not (cache / "weights" / "gn" / "checkpoint-rs.tar").exists()
    path = S.fetch("gn", progress=False, retries=0)
    assert srv.requests[-1][1] == f"bytes={half}-"
    assert path.read_bytes() == body and not part.exists()


def test_a_cut_within_one_fetch_is_resumed(files, serve):
    body = files["good"].read_bytes()
    srv = serve(_gn(body), mode="drop", drops=2)
    assert S.fetch("gn", progress=False, retries=3).read_bytes() == body
    assert [r for _, r in srv.requests][0] is None and all(r and r != "bytes=0-" for _, r in srv.requests[1:])
    assert len(srv.requests) == 3


def test_a_server_ignoring_range_restarts_from_zero(files, serve, cache):
    body = files["good"].read_bytes()
    srv = serve(_gn(body), mode="norange")
    part = cache / "weights" / "gn" / "checkpoint-rs.tar.part"
    part.parent.mkdir(parents=True)
    part.write_bytes(b"\0" * 1000)  # a stale start, not a prefix of the file
    assert S.fetch("gn", progress=False).read_bytes() == body
    assert srv.requests == [("/gn/checkpoint-rs.tar", "bytes=1000-")]


def test_a_part_file_longer_than_the_file_starts_again(files, serve, cache):
    body = files["good"].read_bytes()
    serve(_gn(body))
    part = cache / "weights" / "gn" / "checkpoint-rs.tar.part"
    part.parent.mkdir(parents=True)
    part.write_bytes(b"\0" * (len(body) + 10))
    assert S.fetch("gn", progress=False).read_bytes() == body


def test_a_tampered_file_is_refused_on_fetch_load_and_import(files, serve, cache, tmp_path):
    body = files["good"].read_bytes()
    serve(_gn(body))
    path = S.fetch("gn", progress=False)
    tampered = bytearray(body)
    tampered[-1] ^= 0xFF
    path.write_bytes(bytes(tampered))
    for call in (lambda: S.fetch("gn", progress=False), lambda: U.resolve_checkpoint(GN.WEIGHTS),
                 lambda: make_detector("gn")):
        with pytest.raises((CheckpointError, DetectorError), match="SHA-256") as err:  # the registry wraps
            call()
        msg = str(err.value)
        assert "\n" not in msg and str(path) in msg and hashlib.sha256(body).hexdigest() in msg
        assert str(cache / "weights" / "manifest.json") in msg
    copy = tmp_path / "copy.tar"
    copy.write_bytes(bytes(tampered))
    with pytest.raises(CheckpointError, match="refusing to import"):
        S.import_file(copy, "gn")
    path.write_bytes(body[:-10])  # another size: refused on the size alone
    with pytest.raises(CheckpointError, match=f"{len(body)} bytes"):
        U.resolve_checkpoint(GN.WEIGHTS)
    assert S.import_file(files["good"], "gn") == path and path.read_bytes() == body  # the recorded file again
    assert U.resolve_checkpoint(GN.WEIGHTS) == path
    assert S.fetch("gn", progress=False, force=True).read_bytes() == body


def test_fetch_refuses_a_wrong_file_before_installing_it(files, serve, cache):
    serve(_gn(files["wrong"].read_bytes()))
    with pytest.raises(CheckpointError, match="nothing installed") as err:
        S.fetch("gn", progress=False)
    assert "\n" not in str(err.value) and "does not match the model layout" in str(err.value)
    folder = cache / "weights" / "gn"
    assert not list(folder.iterdir())  # neither the file nor a .part to resume
    assert "gn/checkpoint-rs.tar" not in U.read_manifest()


def test_import_installs_a_good_file_and_refuses_a_wrong_one(files, cache, capsys):
    assert cli.main(["weights", "import", str(files["good"]), "--detector", "gn"]) == 0
    out = capsys.readouterr().out
    dest = cache / "weights" / "gn" / "checkpoint-rs.tar"
    sha = hashlib.sha256(files["good"].read_bytes()).hexdigest()
    assert str(dest) in out and sha in out and dest.read_bytes() == files["good"].read_bytes()
    assert U.read_manifest()["gn/checkpoint-rs.tar"]["sha256"] == sha
    for bad, why in ((files["wrong"], "does not match the model layout"), (files["junk"], "not a torch checkpoint")):
        assert cli.main(["weights", "import", str(bad), "--detector", "gn", "--variant", "kinect"]) == 2
        err = _err_line(capsys)
        assert "refusing to import" in err and why in err and "nothing installed" in err
    assert not (cache / "weights" / "gn" / "checkpoint-kn.tar").exists()
    assert set(U.read_manifest()) == {"gn/checkpoint-rs.tar"}
    assert cli.main(["weights", "import", str(files["good"].parent / "nope.tar"), "--detector", "gn"]) == 2
    assert "is not a file" in _err_line(capsys)


def test_a_file_put_in_place_by_hand_is_verified_and_recorded(files, cache, capsys):
    folder = cache / "weights" / "gn"
    folder.mkdir(parents=True)
    shutil.copy(files["good"], folder / "checkpoint-rs.tar")
    shutil.copy(files["wrong"], folder / "checkpoint-kn.tar")
    assert cli.main(["weights", "fetch", "gn", "--quiet"]) == 0  # nothing to download: no server
    assert "already installed" in capsys.readouterr().out
    assert U.read_manifest()["gn/checkpoint-rs.tar"]["sha256"] == hashlib.sha256(files["good"].read_bytes()).hexdigest()
    assert cli.main(["weights", "fetch", "gn", "--variant", "kinect", "--quiet"]) == 2
    err = _err_line(capsys)
    assert "is no gn checkpoint" in err and "grare-sim weights fetch gn --variant kinect --force" in err
    assert set(U.read_manifest()) == {"gn/checkpoint-rs.tar"}


def test_offline_fetch_fails_in_one_line_naming_import(cache, monkeypatch, capsys):
    monkeypatch.setenv(S.URL_ENV, f"http://127.0.0.1:{_closed_port()}")
    assert cli.main(["weights", "fetch", "gn", "--quiet"]) == 2
    err = _err_line(capsys)
    assert "cannot reach 127.0.0.1" in err and "grare-sim weights import FILE --detector gn" in err
    assert "checkpoint-rs.tar" in err and U.OFFICIAL_URLS["gn"]["realsense"] in err
    url = f"http://127.0.0.1:{_closed_port()}/x.tar"
    assert cli.main(["weights", "fetch", "eg", "--variant", "kinect", "--url", url, "--quiet"]) == 2
    err = _err_line(capsys)
    assert "grare-sim weights import FILE --detector eg --variant kinect" in err and "economicgrasp_kinect" in err
    assert not (cache / "weights" / "eg" / "economicgrasp_kinect.tar").exists()


def test_sbg_has_no_direct_link_and_says_so(capsys):
    assert cli.main(["weights", "fetch", "sbg"]) == 2
    err = _err_line(capsys)
    assert "Google Drive folder" in err and U.BY_HAND["sbg"] in err and "grare-sim weights import" in err


def test_list_shows_links_and_what_is_installed(files, cache, capsys):
    assert cli.main(["weights", "list"]) == 0
    out = capsys.readouterr().out
    for det in ("eg", "gn", "sbg"):
        for fname in S.published(det).files.values():
            assert re.search(rf"^{det} +\w+ +{re.escape(fname)}$", out, re.M), (det, fname)
    for urls in U.OFFICIAL_URLS.values():
        assert all(u in out for u in urls.values())
    assert "download checkpoint-rs.tar by hand, then grare-sim weights import FILE --detector sbg" in out
    assert "installed  no (grare-sim weights fetch eg)" in out and "installed  /" not in out
    S.import_file(files["good"], "gn")
    assert cli.main(["weights", "list"]) == 0
    out = capsys.readouterr().out
    dest = cache / "weights" / "gn" / "checkpoint-rs.tar"
    assert f"installed  {dest}, " in out and hashlib.sha256(dest.read_bytes()).hexdigest() in out
    assert cli.main(["weights", "list", "--json"]) == 0
    rows = {(r["detector"], r["variant"]): r for r in json.loads(capsys.readouterr().out)["files"]}
    assert rows["gn", "realsense"]["installed"] and rows["gn", "realsense"]["size"] == dest.stat().st_size
    assert not rows["eg", "realsense"]["installed"] and rows["sbg", "kinect"]["url"] is None


def test_missing_weights_name_the_fetch_and_import_commands():
    with pytest.raises(DetectorError) as err:
        make_detector("eg")
    msg = str(err.value)
    assert "\n" not in msg and "grare-sim weights fetch eg" in msg
    assert "grare-sim weights import FILE --detector eg" in msg
    with pytest.raises(DetectorError, match="grare-sim weights fetch gn --variant kinect"):
        make_detector("gn", camera="kinect")
    with pytest.raises(DetectorError) as err:
        make_detector("sbg")
    assert "weights fetch" not in str(err.value) and U.BY_HAND["sbg"] in str(err.value)
    assert "grare-sim weights import FILE --detector sbg" in str(err.value)


def test_sources_official_mirror_and_drive_links(monkeypatch):
    drive = S.source_url("gn")
    assert drive == ("https://drive.usercontent.google.com/download?id=1hd0G8LN6tRpi4742XOTEisbTXNZ-1jmk"
                     "&export=download&confirm=t")
    assert S.source_url("eg", "kinect") == U.OFFICIAL_URLS["eg"]["kinect"]
    assert S.source_url("sbg") is None
    assert S.drive_direct("https://drive.google.com/open?id=abc").endswith("id=abc&export=download&confirm=t")
    assert S.drive_direct("https://example.org/file/d/x") == "https://example.org/file/d/x"
    monkeypatch.setenv(S.URL_ENV, "http://mirror.example/w/")
    assert S.source_url("sbg", "kinect") == "http://mirror.example/w/sbg/checkpoint-kn.tar"
    assert S.source_url("sbg", url="http://x/y.tar") == "http://x/y.tar"


def test_a_confirmation_page_is_followed_once(files, serve):
    body = files["good"].read_bytes()
    page = (b'<html><body><form id="download-form" action="/confirm" method="get">'
            b'<input type="hidden" name="id" value="F1"><input type="hidden" name="confirm" value="t">'
            b'<input type="submit" value="Download anyway"></form></body></html>')
    srv = serve({"/gn/checkpoint-rs.tar": ("text/html; charset=utf-8", page),
                 "/confirm": ("application/octet-stream", body)})
    assert S.fetch("gn", progress=False).read_bytes() == body
    assert srv.requests[-1][0] == "/confirm?id=F1&confirm=t"
    serve({"/gn/checkpoint-kn.tar": ("text/html", b"<html>quota exceeded</html>")})
    with pytest.raises(DetectorError, match="web page instead of the file.*grare-sim weights import"):
        S.fetch("gn", "kinect", progress=False)
