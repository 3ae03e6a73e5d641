"""Workarounds that reach below our own code: glibc's allocator and viser's (and websockets') internals.

Each has its reason beside it, and each does nothing where its target differs (another C library,
another viser), so the rest of the app never touches these internals itself.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import http
import os
import threading

import viser

try:  # viser 1.1.1 serves through websockets' asyncio server (see guard_http_paths)
    import websockets.asyncio.server as ws_server
    from websockets.datastructures import Headers
    from websockets.http11 import Response
except ImportError:
    ws_server = Headers = Response = None

# -- memory of a long session (issue 18) -------------------------------------------------------------
# A session driven from Python with no browser grew from 440 to 459 MiB between runs 20 and 40 of
# benchmarks/memory.py (N 20, K 4, five shapes in turn), and viser's replay buffer by 2 messages a run.
# The RSS is not Python objects (their count stays flat) but glibc's per-thread malloc arenas: every run
# samples in a new thread and its tensors are freed from others, so freed memory is spread over up to
# 8 x cores arenas, each with its own high-water mark. With two arenas and a trim after each run the
# same runs stay at 416-419 MiB from run 20 to run 100, no slower.
_MALLOC_ARENAS = 2
_M_ARENA_MAX = -8  # glibc's mallopt parameter number (malloc.h)
_libc = None


def _glibc():
    """glibc through ctypes, or None on another C library (musl, macOS): then these hooks do nothing."""
    global _libc
    if _libc is None:
        try:
            lib = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            _libc = lib if hasattr(lib, "malloc_trim") and hasattr(lib, "mallopt") else False
        except OSError:
            _libc = False
    return _libc or None


def limit_malloc_arenas() -> None:
    """Cap glibc's malloc arenas at two for this process, unless MALLOC_ARENA_MAX already says how many."""
    libc = _glibc()
    if libc is not None and "MALLOC_ARENA_MAX" not in os.environ:
        libc.mallopt(_M_ARENA_MAX, _MALLOC_ARENAS)


def return_freed_memory() -> None:
    """Give the memory a finished run freed back to the system (glibc's malloc_trim; a few ms)."""
    libc = _glibc()
    if libc is not None:
        libc.malloc_trim(0)


def drop_spent_removals(server: viser.ViserServer) -> None:
    """Forget the removal messages that viser's replay buffer keeps for a browser that connects later.

    A server-level session's messages stay in that buffer forever; a removal has already cancelled its
    creation there, so it tells a new browser nothing, but without a browser they pile up (a chart
    re-created each run, say). Only messages every connected browser has been sent are dropped.
    Reaches into viser 1.1.1's buffer: no public API does this; a different viser skips it.
    """
    try:
        buf = server._websock_server.get_message_buffer()
        with buf.buffer_lock:
            sent = min(buf.generator_cursors.values(), default=buf.message_counter)
            spent = [i for i, m in buf.message_from_id.items() if i <= sent and m.lifecycle_phase == "remove"]
            for i in spent:
                buf.pop_message_locked(i)
    except AttributeError:
        pass


# -- viser's HTTP file server (issue 23) -------------------------------------------------------------
# viser 1.1.1 answers a GET by checking `Path.is_file()` on the URL's path; a segment longer than the
# file system's 255-byte name limit makes that raise ENAMETOOLONG, which websockets turns into an
# HTTP 500 with nothing logged. The guard answers such paths 414 (URI too long) and any other OSError
# from the lookup 404, before or instead of viser's handler.
NAME_MAX = 255
_guard_lock = threading.Lock()
_guarded = False


def guard_http_paths() -> None:
    """Wrap the `process_request` that viser hands to websockets' `serve` (once per process)."""
    global _guarded
    if ws_server is None:  # another websockets: leave viser as it is
        return
    with _guard_lock:
        if _guarded:
            return
        serve = ws_server.serve

        def guarded_serve(*args, process_request=None, **kw):
            if process_request is not None:
                process_request = _guard(process_request)
            return serve(*args, process_request=process_request, **kw)

        ws_server.serve = guarded_serve
        _guarded = True


def _guard(process):
    def answer(status: http.HTTPStatus):
        return Response(status.value, status.phrase.upper(), Headers())

    def guarded(connection, request):
        path = request.path.partition("?")[0]
        if any(len(segment.encode()) > NAME_MAX for segment in path.split("/")):
            return answer(http.HTTPStatus.REQUEST_URI_TOO_LONG)
        try:
            return process(connection, request)
        except OSError as e:
            too_long = e.errno == errno.ENAMETOOLONG
            return answer(http.HTTPStatus.REQUEST_URI_TOO_LONG if too_long else http.HTTPStatus.NOT_FOUND)

    return guarded
