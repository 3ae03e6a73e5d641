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
# The "? Help" window: the keys, then what each folder of the panel is for, top to bottom.
HELP_TEXT = "\n".join((
    "**Keys**: Space play / pause · ← → one update · Home / End the first / last update · "
    "P / N the previous / next phase · Ctrl-K all commands.",
    "",
    "- **Sample** draws K assemblies of the shape with the sampler's knobs; **Stop** ends the run.",
    "- **Shape**: which test shape (its part count is shown), the references beside the samples "
    "(its parts as given, the true assembly), meshes or points, the B-Global baseline.",
    "- **Sampler**: PC or FPC and their knobs: N time steps, C correctors per step (they run before "
    "each step's predictor), C_F final correctors at the smallest σ, the decay d, the step size r, "
    "K and the seed. *Reset to defaults* puts them back.",
    "- **Progress**: the phase, step and σ(t) of the update on screen.",
    "- **Timeline**: scrub every update; *Play* plays the run once and rests on the result (tick "
    "*Loop* to repeat); the playback's length and pace.",
    "- **Record**: a video of this run, or a replay that plays in any browser.",
    "- **Teaching aids**: the caption over the samples (what each step does, its equation one tick "
    "away), presentation mode for a lecture hall, the noisy state x or its mean x̄, trails, score "
    "arrows, the ghost of the truth, one update split into its terms, forward noising.",
    "- **Metrics**: SCD, PA and CA of each sample against the truth, QDS and WQDS across them, and "
    "what each one means.",
    "- **Step through**: one update or one phase at a time.",
))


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
            # Plain words at the ends: Debian's chromium has no glyph for ⏮ and ⏭ (they drew as empty boxes).
            self.gui_step = gui.add_button_group("Step", ("First", "◀ Prev", "Next ▶", "Last"))
            self.gui_phase = gui.add_button_group("Phase", ("◀ previous phase", "next phase ▶"))
            self.gui_help = gui.add_markdown(KEYS_HELP)
        session.panels.gui_help.on_click(lambda _: self.show_help())
        steps = {"First": self.first, "◀ Prev": lambda: self.step(-1), "Next ▶": lambda: self.step(1), "Last": self.last}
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

    def show_help(self) -> None:
        """Open the help window (the panel's "? Help"): the keys and the folders."""
        gui = self.session.target.gui
        with gui.add_modal("Score-PA viewer · help") as modal:
            gui.add_markdown(HELP_TEXT)
            gui.add_button("Close").on_click(lambda _: modal.close())
        self.help_modal = modal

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
