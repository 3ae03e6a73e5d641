"""The replay server serves regular files inside its folder, and nothing else."""

from __future__ import annotations

import urllib.error
import urllib.request

import pytest

from scorepa_viz.app.capture.replay import serve_replay


@pytest.fixture()
def served(tmp_path):
    root = tmp_path / "replay"
    (root / "sub").mkdir(parents=True)
    (root / "index.html").write_text("<html>client</html>")
    (root / "recording.viser").write_bytes(b"viser")
    (root / "sub" / "inner.txt").write_text("inner")
    secret = tmp_path / "secret.txt"
    secret.write_text("secret")
    (root / "leak.txt").symlink_to(secret)
    (root / "leakdir").symlink_to(tmp_path)
    httpd, url = serve_replay(root)
    base = url.split("/index.html")[0]
    yield base
    httpd.shutdown()


def status(url: str) -> tuple[int, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=10) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, b""


def test_files_inside_the_folder_are_served(served):
    assert status(served + "/index.html") == (200, b"<html>client</html>")
    assert status(served + "/") == (200, b"<html>client</html>")
    assert status(served + "/sub/inner.txt") == (200, b"inner")


def test_folders_are_never_listed(served):
    assert status(served + "/sub/")[0] == 404


def test_symlinks_out_of_the_folder_are_refused(served):
    assert status(served + "/leak.txt")[0] == 404
    assert status(served + "/leakdir/secret.txt")[0] == 404
    assert status(served + "/leakdir/")[0] == 404
