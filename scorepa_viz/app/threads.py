"""One background thread slot with its cancel flag: what a session runs its sampling, replay and tasks in."""

from __future__ import annotations

import threading
from typing import Callable


class Background:
    """At most one thread at a time, named `scorepa-<kind>-<owner>`; `fn(cancel, *args)` checks `cancel`.

    `start` and `stop` may be called from different threads (a finished run starts its own playback
    while a callback may stop it): the slot's own lock keeps the pair consistent. The join happens
    outside that lock, so a thread being joined may still call `start` or `stop` on other slots.
    """

    def __init__(self, kind: str, owner: object, join_s: float, must_stop: bool = False):
        self.kind, self.owner, self.join_s, self.must_stop = kind, owner, join_s, must_stop
        self.cancel = threading.Event()
        self.thread: threading.Thread | None = None
        self._lock = threading.Lock()

    @property
    def alive(self) -> bool:
        thread = self.thread
        return thread is not None and thread.is_alive()

    def start(self, fn: Callable[..., None], *args, kind: str | None = None) -> None:
        """Run `fn(cancel, *args)` in a new thread (stop() the previous one first)."""
        with self._lock:
            self.cancel = threading.Event()
            self.thread = threading.Thread(target=fn, args=(self.cancel, *args), daemon=True,
                                           name=f"scorepa-{kind or self.kind}-{id(self.owner):x}")
            self.thread.start()

    def join(self, timeout: float | None = None) -> bool:
        """Wait for the thread; True when none runs any more."""
        thread = self.thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)
        return thread is None or not thread.is_alive() or thread is threading.current_thread()

    def stop(self) -> None:
        """Set the cancel flag and join the thread (unless called from it).

        Raises RuntimeError, for a slot that must stop, when the thread outlives `join_s` (a stuck
        model call): better said than a second loop started silently beside it.
        """
        with self._lock:
            self.cancel.set()
            thread, self.thread = self.thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=self.join_s)
            if self.must_stop and thread.is_alive():
                with self._lock:  # still this slot's: `alive` keeps saying so
                    if self.thread is None:
                        self.thread = thread
                raise RuntimeError(f"the previous {self.kind} thread did not stop")
