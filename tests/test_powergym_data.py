"""PowerGym data: manifest, lookup order, and the downloader against a local HTTP server.

The server serves the data folder (``$SB3_INTSAC_POWERGYM_DATA``, else ``<repo>/../shared/powergym``)
and can corrupt, cut short or withhold chosen files.
"""

from __future__ import annotations

import http.server
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from sb3_intsac.envs.powergym import data

FILES_13BUS = [e.path for e in data.system_files("13Bus")]


class _Handler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):  # keep the test output quiet
        pass

    def do_GET(self):
        server = self.server
        path = self.path.lstrip("/")
        server.requests.append(path)
        if path in server.trickle:  # one byte every 50 ms: the per-read timeout never fires (bounded: 10 s)
            body = (Path(self.directory) / path).read_bytes()
            self.send_response(200)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            try:
                for k in range(min(len(body), 200)):
                    self.wfile.write(body[k : k + 1])
                    self.wfile.flush()
                    time.sleep(0.05)
            except OSError:  # the client gave up
                pass
            self.close_connection = True
            return
        if path in server.corrupt or path in server.truncate:
            body = (Path(self.directory) / path).read_bytes()
            if path in server.corrupt:
                body = body[:-1] + bytes([body[-1] ^ 0xFF])
            self.send_response(200)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            if path in server.truncate:
                self.wfile.write(body[: len(body) // 2])
                self.wfile.flush()
                self.close_connection = True
                self.connection.shutdown(socket.SHUT_RDWR)
            else:
                self.wfile.write(body)
            return
        super().do_GET()


@pytest.fixture()
def server(data_dir):
    def handler(*a, **kw):
        return _Handler(*a, directory=str(data_dir), **kw)

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    httpd.requests, httpd.corrupt, httpd.truncate, httpd.trickle = [], set(), set(), set()
    httpd.url = f"http://127.0.0.1:{httpd.server_address[1]}/"
    thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    yield httpd
    httpd.shutdown()
    httpd.server_close()


def _leftovers(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


def test_manifest_is_the_shared_one_and_the_data_verifies(data_dir):
    manifest = data.load_manifest()
    assert len(manifest) == 81 and "LICENSE" in manifest
    assert all(len(e.sha1) == 40 for e in manifest.values())
    shipped = data.__file__.replace("data.py", "manifest.tsv")
    if (data_dir / "MANIFEST.tsv").exists():
        assert Path(shipped).read_text() == (data_dir / "MANIFEST.tsv").read_text()
    for folder in ("13Bus", "34Bus", "123Bus", "8500-Node"):
        absent = data.verify_system(data_dir, folder)
        assert set(absent) <= data.OPTIONAL_FILES
    assert data.git_blob_sha1(b"hello\n") == "ce013625030ba8dba906f756967f9e9ca394464a"  # git hash-object


def test_download_verifies_and_skips_what_is_there(server, tmp_path):
    dest = tmp_path / "dl"
    root = data.fetch(dest, FILES_13BUS, base_url=server.url, timeout=10)
    assert root == dest
    assert _leftovers(dest) == sorted(FILES_13BUS)
    data.verify(dest, FILES_13BUS)
    assert len(server.requests) == len(FILES_13BUS)
    data.fetch(dest, FILES_13BUS, base_url=server.url)
    assert len(server.requests) == len(FILES_13BUS), "valid files were downloaded again"
    broken = dest / "systems" / "13Bus" / "Battery.csv"
    broken.write_text("name\n")
    data.fetch(dest, FILES_13BUS, base_url=server.url)
    assert server.requests[-1] == "systems/13Bus/Battery.csv"
    data.verify(dest, FILES_13BUS)


def test_corrupted_download_is_rejected(server, tmp_path):
    target = "systems/13Bus/IEEELineCodes.dss"
    server.corrupt.add(target)
    with pytest.raises(data.PowerGymDataError, match=r"IEEELineCodes\.dss does not match the manifest"):
        data.fetch(tmp_path, [target], base_url=server.url)
    assert _leftovers(tmp_path) == []


def test_interrupted_download_leaves_nothing(server, tmp_path):
    target = "systems/13Bus/IEEE13Nodeckt_daily.dss"
    server.truncate.add(target)
    with pytest.raises(data.PowerGymDownloadError, match=r"IEEE13Nodeckt_daily\.dss"):
        data.fetch(tmp_path, ["systems/13Bus/Battery.csv", target], base_url=server.url)
    assert _leftovers(tmp_path) == ["systems/13Bus/Battery.csv"]


def test_offline_and_stalled_servers_give_one_clear_error(tmp_path):
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(data.PowerGymDownloadError, match=f"offline.*{data.DATA_ENV_VAR}.*data_dir="):
        data.fetch(tmp_path, FILES_13BUS, base_url=f"http://127.0.0.1:{port}/")
    with socket.socket() as stalled:  # accepts connections, never answers
        stalled.bind(("127.0.0.1", 0))
        stalled.listen(4)
        url = f"http://127.0.0.1:{stalled.getsockname()[1]}/"
        with pytest.raises(data.PowerGymDownloadError, match="timed out"):
            data.fetch(tmp_path, FILES_13BUS[:1], base_url=url, timeout=0.5)
    assert list(tmp_path.rglob("*")) == []  # no file and no empty folder


def test_a_trickling_server_hits_the_deadline_and_leaves_nothing(server, tmp_path):
    target = "systems/13Bus/IEEE13Nodeckt_daily.dss"
    server.trickle.add(target)
    dest = tmp_path / "cache"
    start = time.monotonic()
    with pytest.raises(data.PowerGymDownloadError, match="too slow.*deadline"):
        data.fetch(dest, [target], base_url=server.url, timeout=5, deadline=0.5)
    assert time.monotonic() - start < 5
    assert not dest.exists()  # no .part file, no empty folders


def test_sigterm_during_a_download_leaves_no_part_file(server, tmp_path):
    target = "systems/13Bus/IEEE13Nodeckt_daily.dss"
    server.trickle.add(target)
    dest = tmp_path / "cache"
    code = (
        f"from sb3_intsac.envs.powergym import data\n"
        f"data.fetch({str(dest)!r}, [{target!r}], base_url={server.url!r}, timeout=30, deadline=60)"
    )
    process = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while not list(dest.rglob("*.part")) and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.02)
    assert list(dest.rglob("*.part")), "the download must be in flight"
    process.terminate()
    process.wait(timeout=30)
    assert process.returncode != 0
    assert not dest.exists() or not [p for p in dest.rglob("*")], "a .part file or an empty folder was left"


def test_a_folder_that_cannot_be_written_is_not_called_offline(server, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    with pytest.raises(data.PowerGymDataError, match="cannot write the PowerGym data into") as error:
        data.fetch(blocker / "cache", FILES_13BUS[:1], base_url=server.url)
    assert "offline" not in str(error.value)


def test_download_cli_refuses_what_is_not_a_url(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "sb3_intsac.envs.powergym", "download", "--dest", str(tmp_path), "--url", "notaurl"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "argument --url: 'notaurl' is not a URL" in result.stderr
    with pytest.raises(ValueError, match="not a URL"):
        data.fetch(tmp_path, FILES_13BUS[:1], base_url="notaurl")


def test_missing_required_file_on_server(server, tmp_path, data_dir):
    with pytest.raises(data.PowerGymDownloadError, match="HTTP 404"):
        data.fetch(tmp_path, ["LICENSE"], base_url=server.url + "no/such/folder/")
    optional = sorted(data.OPTIONAL_FILES)
    if not (data_dir / optional[0]).exists():  # an optional file the server lacks is skipped with a warning
        with pytest.warns(UserWarning, match="bic_loadshape.csv"):
            data.fetch(tmp_path, optional, base_url=server.url)
    with pytest.raises(ValueError, match="not in the PowerGym manifest"):
        data.fetch(tmp_path, ["systems/13Bus/nope.dss"], base_url=server.url)


def test_lookup_order_and_first_use_download(server, tmp_path, monkeypatch, data_dir):
    pytest.importorskip("dss")
    from sb3_intsac.envs.powergym import PowerGymEnv

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setenv(data.URL_ENV_VAR, server.url)
    monkeypatch.delenv(data.DATA_ENV_VAR, raising=False)
    cache = data.default_cache_dir()
    assert cache.is_relative_to(tmp_path / "cache")
    with pytest.raises(data.PowerGymDataError, match="download"):
        data.find_data_dir(None, "13Bus", download=False)
    env = PowerGymEnv("13Bus")  # first use: downloads the system into the cache
    assert env.data_dir == cache
    assert sorted(server.requests) == sorted(FILES_13BUS)
    data.verify(cache, FILES_13BUS)
    PowerGymEnv("13Bus")
    assert len(server.requests) == len(FILES_13BUS)
    # the environment variable beats the cache, an explicit data_dir beats both
    monkeypatch.setenv(data.DATA_ENV_VAR, str(data_dir))
    assert data.find_data_dir(None, "13Bus") == data_dir
    assert data.find_data_dir(cache, "13Bus") == cache
    assert data.find_data_dir(data_dir / "systems") == data_dir  # the systems/ folder itself is accepted


def test_cli_downloads_everything(server, tmp_path):
    dest = tmp_path / "all"
    out = subprocess.run(
        [sys.executable, "-m", "sb3_intsac.envs.powergym", "download", "--dest", str(dest), "--url", server.url],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    assert "PowerGym data ready" in out.stdout
    expected = sorted(p for p in data.load_manifest() if (dest / p).exists() or p not in data.OPTIONAL_FILES)
    assert _leftovers(dest) == expected
    from sb3_intsac.envs.powergym.__main__ import main

    assert main(["verify", str(dest)]) == 0
    (dest / "LICENSE").write_text("changed")
    assert main(["verify", str(dest)]) == 1
