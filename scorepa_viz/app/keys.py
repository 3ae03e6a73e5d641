"""Keyboard and stepping: hotkeys (viser's command palette) and Prev / Next buttons over the recorded timeline.

    Space        play / pause              ← / →      one update back / on
    Home / End   the first / last update   P / N      the start of the previous / next phase

Phases are the sampler's stages: the prior draw, the PC steps (predictor and corrector updates),
the final correctors, the final predictor (ODE steps for the ODE sampler). Every key is also a
command in viser's palette (Cmd/Ctrl-K), so it is discoverable.
"""

from __future__ import annotations

import threading

import viser

STAGES = {"prior": "prior", "predictor": "PC steps", "corrector": "PC steps", "final-corrector": "final correctors",
          "final-predictor": "final predictor", "ode": "ODE steps"}
KEYS_HELP = ("**Keys** · Space play/pause · ←/→ one update · Home/End first/last · P/N previous/next phase "
             "(all in the command palette, Ctrl-K)")


def stage_of(phase: str) -> str:
    return STAGES.get(phase, phase)


def phase_start(phases: list[str], frame: int, direction: int) -> int:
    """The first frame of the next (direction +1) or previous (-1) stage from `frame`.

    Backwards from inside a stage goes to that stage's start first, then to the one before. Stays
    at the ends.
    """
    n = len(phases)
    frame = min(max(frame, 0), n - 1)

    def start(f: int) -> int:
        while f > 0 and stage_of(phases[f - 1]) == stage_of(phases[f]):
            f -= 1
        return f

    if direction > 0:
        f = frame
        while f < n - 1 and stage_of(phases[f + 1]) == stage_of(phases[frame]):
            f += 1
        return min(f + 1, n - 1)
    here = start(frame)
    return here if here < frame else start(max(here - 1, 0))


class Keys:
    """The hotkeys and the Step folder (Prev / Next, phase jumps) of one tab's session."""

    def __init__(self, session):
        self.session = session
        # viser runs callbacks on a thread pool: two quick presses must not both step from the same frame.
        self._lock = threading.Lock()
        gui = session.target.gui
        with gui.add_folder("Step through"):
            self.gui_step = gui.add_button_group("Step", ("⏮", "◀ Prev", "Next ▶", "⏭"))
            self.gui_phase = gui.add_button_group("Phase", ("◀ previous phase", "next phase ▶"))
            self.gui_help = gui.add_markdown(KEYS_HELP)
        steps = {"⏮": self.first, "◀ Prev": lambda: self.step(-1), "Next ▶": lambda: self.step(1), "⏭": self.last}
        self.gui_step.on_click(lambda e: steps[e.target.value]())
        self.gui_phase.on_click(lambda e: self.phase(-1 if e.target.value.startswith("◀") else 1))
        self.commands: dict[str, viser.CommandHandle] = {}
        for label, key, action in (("Play / pause", "space", session.toggle_play),
                                   ("Previous update", "arrowleft", lambda: self.step(-1)),
                                   ("Next update", "arrowright", lambda: self.step(1)),
                                   ("First update", "home", self.first),
                                   ("Last update", "end", self.last),
                                   ("Previous phase", "P", lambda: self.phase(-1)),
                                   ("Next phase", "N", lambda: self.phase(1))):
            handle = gui.add_command(label, hotkey=key, description=f"timeline ({key})")
            handle.on_trigger(lambda _, action=action: action())
            self.commands[label] = handle

    def _can_step(self) -> bool:
        s = self.session
        return bool(s.recordings) and not s.sampling and not s.busy

    def _go(self, target) -> None:
        """Show frame `target(current frame)` (a pause when playing back)."""
        with self._lock:
            if not self._can_step():
                return
            if self.session.playing:
                self.session.toggle_play()  # a step is a pause
            self.session.show_frame(target(self.session.frame))

    def step(self, delta: int) -> None:
        self._go(lambda f: f + delta)

    def first(self) -> None:
        self._go(lambda f: 0)

    def last(self) -> None:
        self._go(lambda f: self.session.frames - 1)

    def phase(self, direction: int) -> None:
        def target(f: int) -> int:
            rec = max(self.session.recordings, key=lambda r: r.n_frames)
            return phase_start(rec.phase[:rec.n_frames], f, direction)

        self._go(target)
