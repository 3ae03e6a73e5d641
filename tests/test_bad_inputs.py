"""Bad inputs to the long-running commands: one line on stderr, exit 2, no traceback, nothing started."""

import subprocess
import sys

import pytest


def cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "scorepa_viz.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout)


def assert_one_line_error(r, needle):
    assert r.returncode == 2, (r.returncode, r.stderr[-1500:])
    assert "Traceback" not in r.stderr
    lines = [line for line in r.stderr.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and needle in lines[0], r.stderr


@pytest.mark.parametrize("args,needle", [
    (["--port", "70000"], "--port"),
    (["--port", "-1"], "--port"),
    (["--host", "8.8.8.8"], "not an address of this machine"),
    (["--host", "bogus.invalid"], "not a known host"),
    (["--host", "0.0.0.0"], "--allow-remote"),
    (["--max-fps", "0"], "--max-fps"),
])
def test_the_viewer_refuses_bad_serving_settings_before_loading_anything(args, needle):
    # Each of these used to hang or serve silently; a timeout here is a failure too.
    assert_one_line_error(cli("--category", "chair", *args, timeout=60), needle)


@pytest.mark.parametrize("args,needle", [(["--port", "70000"], "--port"), (["--host", "bogus.invalid"], "not a known host")])
def test_replay_refuses_bad_serving_settings(tmp_path, args, needle):
    (tmp_path / "recording.viser").write_bytes(b"")
    assert_one_line_error(cli("replay", tmp_path, *args, timeout=60), needle)


def test_replay_on_a_port_in_use_is_a_one_line_error(tmp_path):
    import socket

    (tmp_path / "recording.viser").write_bytes(b"")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        r = cli("replay", tmp_path, "--port", s.getsockname()[1], timeout=60)
    assert_one_line_error(r, "can't serve")


@pytest.mark.parametrize("args,needle", [(["--shapes", "0"], "--shapes"), (["--shapes", "-1"], "--shapes"),
                                         (["--threads", "-1"], "--threads")])
def test_eval_refuses_bad_counts(args, needle):
    assert_one_line_error(cli("eval", "--category", "chair", *args), needle)
