"""The motion library's command line and build edges a new user meets (issue 14, third new-user pass).

A mode added to an existing library, a ``--scheduler`` that is malformed, silent, not a Dask scheduler or
has no workers, the cold-plan command of a task's script, failed plans named by their parameters, and the
query's checks of its options. No test here plans a library: the CLI tests use the session's library of
conftest.py (``library_built``, copied before it is touched).
"""

from __future__ import annotations

import json
import socket
import threading
import time

import pytest

from excavator_pin import librarybuild
from excavator_pin.librarybuild import MANIFEST, LibraryError, _prepare, build_library
from excavator_pin.libraryspec import load_spec


def _spec(tmp_path, text: str, name: str = "spec.toml"):
    p = tmp_path / name
    p.write_text(text)
    return load_spec(p)


# -- an existing library: a mode added, the base script compared by its content ------------------------------


def test_a_mode_added_to_an_existing_library_is_accepted(tmp_path):
    """The base script's comment header names the spec's first mode: adding a mode in front used to be refused
    as 'built from another base script'."""
    lib = tmp_path / "lib"
    grid = "[grid]\ndig_x = [7.0, 7.6]\n"
    _prepare(lib, _spec(tmp_path, 'modes = ["min-time-direct"]\n' + grid, "a.toml"))
    _, _, manifest = _prepare(lib, _spec(tmp_path, 'modes = ["min-time", "min-time-direct"]\n' + grid, "b.toml"))
    assert manifest["modes"] == ["min-time", "min-time-direct"]
    assert json.loads((lib / MANIFEST).read_text())["modes"] == ["min-time", "min-time-direct"]


def test_a_moved_base_script_is_the_same_base_but_another_one_is_refused(tmp_path):
    """The header's source path (e.g. a re-installed package) is not the script; a changed table is."""
    from excavator_pin.model import load_model
    from excavator_pin.script import default_script_path

    lib = tmp_path / "lib"
    spec_text = 'modes = ["min-time-direct"]\n[grid]\ndig_x = [7.0, 7.6]\n'
    _prepare(lib, _spec(tmp_path, spec_text))
    m = json.loads((lib / MANIFEST).read_text())
    source = m["base_script"]["source"]
    assert "base/script.toml" not in source  # the spec's base script, not the library's copy of it
    m["base_script"]["text"] = m["base_script"]["text"].replace("# Base script: ", "# Base script: /old/place", 1)
    (lib / MANIFEST).write_text(json.dumps(m))
    _prepare(lib, _spec(tmp_path, spec_text))  # accepted
    assert json.loads((lib / MANIFEST).read_text())["base_script"]["source"] == source

    cycle = default_script_path(load_model(None)).read_text()
    assert "box_height = 2.9" in cycle
    (tmp_path / "other.toml").write_text(cycle.replace("box_height = 2.9", "box_height = 2.7"))
    other = 'script = "other.toml"\n' + spec_text
    with pytest.raises(LibraryError, match="another base script"):
        _prepare(lib, _spec(tmp_path, other, "other_spec.toml"))


# -- --scheduler ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("address", ["notanaddress", "tcp://host", "http://127.0.0.1:8787", "tcp://host:abc"])
def test_a_malformed_scheduler_address_is_refused_before_the_library_is_made(tmp_path, address):
    spec = _spec(tmp_path, 'modes = ["min-time-direct"]\n[grid]\ndig_x = [7.0, 7.6]\n')
    with pytest.raises(LibraryError, match=r"--scheduler .*expected a Dask scheduler address such as tcp://"):
        build_library(spec, tmp_path / "lib", scheduler=address)
    assert not (tmp_path / "lib").exists()


class _Server:
    """A TCP server on 127.0.0.1 that is not a Dask scheduler: it says nothing, or sends ``reply``."""

    def __init__(self, reply: bytes = b"") -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(4)
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.reply, self.conns = reply, []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(c)
            if self.reply:
                c.sendall(self.reply)

    def close(self) -> None:
        for c in self.conns:
            c.close()
        self.sock.close()


@pytest.mark.parametrize(
    "reply, match",
    [
        (b"", "no Dask scheduler answered there within 1 s"),  # Dask itself waits for its handshake forever
        (b"HTTP/1.0 400 Bad request\r\n\r\n" * 4, "does not speak Dask's protocol"),  # (read as a frame length)
    ],
)
def test_a_server_that_is_not_a_dask_scheduler_is_named_in_time(monkeypatch, reply, match):
    monkeypatch.setattr(librarybuild, "SCHEDULER_TIMEOUT_S", 1.0)
    server = _Server(reply)
    try:
        t0 = time.monotonic()
        with pytest.raises(LibraryError, match=match) as exc:
            librarybuild._cluster(1, server.address)
        assert time.monotonic() - t0 < 10
        assert server.address in str(exc.value)
    finally:
        server.close()


def test_a_scheduler_without_workers_is_named_and_one_with_a_worker_is_used(monkeypatch):
    """A scheduler with no worker used to end the build with Dask's bare 'No valid workers found'."""
    from distributed import LocalCluster

    monkeypatch.setattr(librarybuild, "SCHEDULER_TIMEOUT_S", 1.0)
    with LocalCluster(
        n_workers=0, processes=False, protocol="tcp", host="127.0.0.1", dashboard_address=None
    ) as cluster:
        with pytest.raises(LibraryError, match=r"has no workers .*dask worker tcp://127\.0\.0\.1:\d+ --nthreads 1"):
            librarybuild._cluster(1, cluster.scheduler_address)
        cluster.scale(1)
        monkeypatch.setattr(librarybuild, "SCHEDULER_TIMEOUT_S", 20.0)
        client, local = librarybuild._cluster(1, cluster.scheduler_address)
        try:
            assert local is None and len(client.scheduler_info()["workers"]) == 1
        finally:
            client.close()
