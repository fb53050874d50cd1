"""``grasp-studio data download`` against a local HTTP server: the file lands only when its
SHA-256 matches; a mismatch, a missing file or a dead server leave nothing behind."""

from __future__ import annotations

import contextlib
import functools
import hashlib
import http.server
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from grasp_studio.cli import main
from grasp_studio.resources import DATA_ENVIRONMENT_VARIABLE, default_data_path


@contextlib.contextmanager
def serving(folder: Path) -> Iterator[str]:
    """An HTTP server for ``folder`` on a free port of 127.0.0.1, in a thread; its base URL."""
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(folder))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
        thread.join()


@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[str, bytes]]:
    folder = tmp_path / "www"
    folder.mkdir()
    payload = bytes(range(256)) * 1000  # several chunks
    (folder / "dataset.zip").write_bytes(payload)
    with serving(folder) as url:
        yield url, payload


def _run(argv: list[str]) -> int:
    try:
        main(argv)
    except SystemExit as exit_:
        return int(exit_.code or 0)
    return 0


def test_a_download_with_the_right_checksum_lands_whole(
    served: tuple[str, bytes], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    url, payload = served
    out = tmp_path / "cache" / "dataset.zip"
    digest = hashlib.sha256(payload).hexdigest()
    argv = ["data", "download", "--url", f"{url}/dataset.zip", "--sha256", digest.upper()]
    assert _run([*argv, "--out", str(out)]) == 0
    assert out.read_bytes() == payload
    assert digest in capsys.readouterr().out
    assert [p.name for p in out.parent.iterdir()] == ["dataset.zip"]  # no temporary left
    # Present and matching: not fetched again (the server's copy changed: a fetch would fail).
    (tmp_path / "www" / "dataset.zip").write_bytes(b"other bytes")
    assert _run([*argv, "--out", str(out)]) == 0
    assert "already there" in capsys.readouterr().out


def test_a_checksum_mismatch_writes_nothing_and_keeps_an_old_file(
    served: tuple[str, bytes], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    url, _ = served
    out = tmp_path / "dataset.zip"
    argv = ["data", "download", "--url", f"{url}/dataset.zip", "--out", str(out)]
    assert _run([*argv, "--sha256", "0" * 64]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert error[-1].startswith("error: ") and "SHA-256" in error[-1] and "0" * 64 in error[-1]
    assert not out.exists() and list(tmp_path.iterdir()) == [tmp_path / "www"]
    out.write_bytes(b"an earlier file")
    assert _run([*argv, "--sha256", "f" * 64, "--force"]) == 2
    assert out.read_bytes() == b"an earlier file"


def test_a_missing_file_or_a_dead_server_is_one_error_line(
    served: tuple[str, bytes], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    url, _ = served
    out = tmp_path / "dataset.zip"
    assert _run(["data", "download", "--url", f"{url}/nothing.zip", "--out", str(out)]) == 2
    assert "404" in capsys.readouterr().err
    with serving(tmp_path) as dead:
        pass  # shut down: nothing listens on its port any more
    assert _run(["data", "download", "--url", f"{dead}/dataset.zip", "--out", str(out)]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert error[-1].startswith("error: ") and "cannot be downloaded" in error[-1]
    assert not out.exists()


def test_the_default_dataset_path_is_a_user_cache_overridable_by_the_environment(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.delenv(DATA_ENVIRONMENT_VARIABLE, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_data_path() == tmp_path / "xdg" / "grasp_studio" / "dataset.zip"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert default_data_path() == Path.home() / ".cache" / "grasp_studio" / "dataset.zip"
    monkeypatch.setenv(DATA_ENVIRONMENT_VARIABLE, str(tmp_path / "mine.zip"))
    assert default_data_path() == tmp_path / "mine.zip"
    assert "shared" not in str(default_data_path())
