"""`scorepa-viz` as a process of its own that starts in milliseconds, for tests that run it many times.

Importing the CLI (torch, viser, trimesh, scipy) takes about three seconds of CPU, and
test_bad_inputs ran it some fifty times. `WarmCli` starts one interpreter that imports the CLI once
and runs nothing else (no torch op, so no OpenMP pool; no Python thread), then forks a child per
command.
Each child is a real process: its own pid, signals, stdin (/dev/null), stdout and stderr (files),
argv and exit status, through the console script's own `entrypoint`. What it cannot show is the
start-up itself, so the tests of a signal during the imports keep a fresh interpreter.

Protocol, one JSON object per line. The test writes {"id", "args", "cwd", "out", "err"} to start a
command, or {"id", "signal"} to signal one; the server answers {"id", "pid"} once forked and
{"id", "returncode"} once that child ended (negative: the signal that ended it, as subprocess
reports it). Commands are named by id, never by pid: pids come round again. The server is the only
reaper, so it signals a child only while it has not reaped it, as subprocess does.
"""

from __future__ import annotations

import atexit
import json
import os
import select
import shutil
import subprocess
import sys
import tempfile
import threading
from concurrent.futures import Future
from pathlib import Path


# -- the server (this file run as a script) --------------------------------------------------------------
def _child(request: dict) -> None:
    """In the forked child: become `scorepa-viz ARGS` and never return."""
    code = 1
    try:
        os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
        for fd, path in ((1, request["out"]), (2, request["err"])):
            opened = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(opened, fd)
            os.close(opened)
        # Python's own streams, now on the files: their buffering and error handling are what a fresh
        # process gets (the server wrote nothing through them, so their buffers are empty).
        sys.stdin, sys.stdout, sys.stderr = sys.__stdin__, sys.__stdout__, sys.__stderr__
        os.chdir(request["cwd"])
        sys.argv = ["scorepa-viz", *request["args"]]
        from scorepa_viz.__main__ import entrypoint

        entrypoint()  # ends in os._exit with the command's status
    except SystemExit as e:  # tyro's usage errors and --help: what the interpreter does with them
        if isinstance(e.code, int) or e.code is None:
            code = e.code or 0
        else:
            print(e.code, file=sys.stderr)
        atexit._run_exitfuncs()
    except BaseException:  # noqa: BLE001 - a crash prints its traceback, as a fresh process would
        sys.excepthook(*sys.exc_info())
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:  # noqa: BLE001 - a child that is leaving anyway
                pass
        os._exit(code)


def serve() -> None:
    import scorepa_viz.cli  # noqa: F401 - the heavy imports, once, before any fork

    # A fork copies only the forking thread: a lock another one held stays held in the child. The
    # imports start no Python thread; numpy's and scipy's OpenBLAS start idle workers of their own,
    # which OpenBLAS shuts down and restarts around a fork (pthread_atfork), as for any forked pool.
    if threading.active_count() != 1:
        sys.exit(f"warm_cli: importing the CLI started threads {threading.enumerate()}; fork would be unsafe")
    pending = b""
    children: dict[int, int] = {}  # id -> pid, until reaped
    while True:
        readable, _, _ = select.select([0], [], [], 0.02)
        if readable:
            chunk = os.read(0, 65536)
            if not chunk:
                break  # the test process closed our stdin: no more commands
            pending += chunk
            while b"\n" in pending:
                line, pending = pending.split(b"\n", 1)
                request = json.loads(line)
                if "signal" in request:
                    if request["id"] in children:
                        os.kill(children[request["id"]], request["signal"])
                    continue
                pid = os.fork()
                if pid == 0:
                    _child(request)
                children[request["id"]] = pid
                _say({"id": request["id"], "pid": pid})
        for rid, pid in list(children.items()):
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                del children[rid]
                _say({"id": rid, "returncode": os.waitstatus_to_exitcode(status)})
    for pid in children.values():  # the test process is leaving: leave no child behind
        os.kill(pid, 9)
        os.waitpid(pid, 0)


def _say(message: dict) -> None:
    os.write(1, (json.dumps(message) + "\n").encode())


# -- the client (in the test process) ----------------------------------------------------------------------
class WarmProcess:
    """One command's child: `pid`, `send_signal`, and `wait` giving a subprocess.CompletedProcess."""

    def __init__(self, cli: "WarmCli", rid: int, args: list[str], pid: int, done: Future, out: Path, err: Path):
        self._cli, self._id, self.args, self.pid, self._done = cli, rid, args, pid, done
        self._out, self._err = out, err

    def send_signal(self, sig: int) -> None:
        self._cli._send({"id": self._id, "signal": int(sig)})  # a no-op once the child has ended

    def wait(self, timeout: float) -> subprocess.CompletedProcess:
        try:
            code = self._done.result(timeout)
        except TimeoutError:
            self.send_signal(9)
            raise subprocess.TimeoutExpired(self.args, timeout) from None
        out, err = self._out.read_text(errors="replace"), self._err.read_text(errors="replace")
        return subprocess.CompletedProcess(["scorepa-viz", *self.args], code, out, err)


class WarmCli:
    """Start the server; `popen(args)` and `run(args, timeout)` run commands in children of it."""

    def __init__(self):
        self._dir = Path(tempfile.mkdtemp(prefix="warm-cli-"))
        self._log = self._dir / "server.err"  # the imports' own warnings, and why the server ended
        with open(self._log, "wb") as log:
            self._server = subprocess.Popen([sys.executable, __file__], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                            stderr=log, cwd=Path(__file__).parent)
        self._lock = threading.Lock()
        self._next = 0
        self._started: dict[int, Future] = {}
        self._ended: dict[int, Future] = {}
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        try:
            for line in self._server.stdout:
                message = json.loads(line)
                with self._lock:
                    table = self._started if "pid" in message else self._ended
                    future = table.pop(message["id"])
                future.set_result(message.get("pid", message.get("returncode")))
        finally:  # the server is gone (or spoke nonsense): nothing that waits may wait for ever
            why = RuntimeError(f"the warm CLI server ended: {self._log.read_text(errors='replace')[-2000:]}")
            with self._lock:
                for f in [*self._started.values(), *self._ended.values()]:
                    f.set_exception(why)
                self._started.clear()
                self._ended.clear()

    def _send(self, message: dict) -> None:
        with self._lock:
            self._server.stdin.write((json.dumps(message) + "\n").encode())
            self._server.stdin.flush()

    def popen(self, args, cwd: Path | str | None = None) -> WarmProcess:
        args = [str(a) for a in args]
        with self._lock:
            self._next += 1
            rid = self._next
            started = self._started[rid] = Future()
            ended = self._ended[rid] = Future()
        out, err = self._dir / f"{rid}.out", self._dir / f"{rid}.err"
        self._send({"id": rid, "args": args, "cwd": str(cwd or os.getcwd()), "out": str(out), "err": str(err)})
        return WarmProcess(self, rid, args, started.result(60), ended, out, err)

    def run(self, args, timeout: float = 120, cwd: Path | str | None = None) -> subprocess.CompletedProcess:
        return self.popen(args, cwd).wait(timeout)

    def close(self) -> None:
        self._server.stdin.close()  # the server kills what still runs, then leaves
        try:
            self._server.wait(60)
        except subprocess.TimeoutExpired:
            self._server.kill()
            self._server.wait()
        self._reader.join(10)
        self._server.stdout.close()
        shutil.rmtree(self._dir, ignore_errors=True)


if __name__ == "__main__":
    serve()
