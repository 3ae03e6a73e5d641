"""One slider for an integer knob that spans decades (N: 2 to 2000): its track is even in log N, its
ticks and its label show N itself.

viser's sliders are linear, and the number box beside one shows the track's position. So the track
runs over positions 0..P, one per step of log10 N small enough that every integer N has a position of
its own (and reads back as itself); the box, which would show the position, is hidden by a style
rule on this slider's id; the label carries N ("N: time steps = 250"). Code reads and assigns N through
`.value`, as for any viser handle.
"""

from __future__ import annotations

import math
from typing import Callable

import viser

from ...sampler_settings import Knob


class LogSlider:
    """A viser slider in log space that reads and takes N; everything else is the slider's own."""

    def __init__(self, gui: viser.GuiApi, knob: Knob, value: int, hint: str | None):
        self.knob, self.min, self.max, self.step = knob, int(knob.lo), int(knob.hi), 1
        self._log_lo = math.log10(self.min)
        # One position per log10 gap of the two largest integers: every N in [lo, hi] gets its own.
        self._per_position = math.log10(self.max / (self.max - 1))
        positions = round((math.log10(self.max) - self._log_lo) / self._per_position)
        marks = tuple((self.position(m), f"{m:g}") for m in knob.marks or () if self.min <= m <= self.max)
        self._callbacks: list[Callable] = []
        self._assigned: float | None = None  # a value being assigned, as given (out of range: clamped by the callbacks)
        self._slider = gui.add_slider(self.labelled(value), min=0, max=positions, step=1,
                                      initial_value=self.position(value), marks=marks, hint=hint)
        self._n = self.value  # the N the callbacks last saw
        # The box beside the track shows its position, not N: hidden (the label shows N).
        self._style = gui.add_html(f'<style>div:has(> [id="{self._slider._impl.uuid}"]) > .mantine-NumberInput-root'
                                   "{display:none}</style>")
        self._slider.on_update(self._moved)

    @property
    def label(self) -> str:
        return self.knob.label

    def labelled(self, n: float) -> str:
        return f"{self.knob.label} = {int(n)}"

    def position(self, n: float) -> int:
        """The track position of N (clamped to [lo, hi])."""
        n = min(max(float(n), self.min), self.max)
        return round((math.log10(n) - self._log_lo) / self._per_position)

    def n_at(self, position: float) -> int:
        return int(round(10 ** (self._log_lo + position * self._per_position)))

    @property
    def value(self) -> int:
        return self._assigned if self._assigned is not None else self.n_at(self._slider.value)

    @value.setter
    def value(self, n: float) -> None:
        """Assign N: the callbacks run when N changes, as for a viser handle (an out-of-range N included,
        so that they can clamp it and say so); not when only the track position would."""
        position = self.position(n)
        unmoved = position == self._slider.value
        self._assigned = n
        try:
            if not unmoved:
                self._slider.value = position
            elif n != self.n_at(position):
                self._moved(None)
        finally:
            self._assigned = None
        self._n = self.value
        self._slider.label = self.labelled(self._n)

    def on_update(self, callback: Callable) -> Callable:
        self._callbacks.append(callback)
        return callback

    def _moved(self, event) -> None:
        n = self.value
        if n == self._n:  # the track moved within one N (at small N one spans hundreds of positions)
            return
        self._n = n
        self._slider.label = self.labelled(n)
        for callback in list(self._callbacks):
            callback(event)

    def __getattr__(self, name: str):  # disabled, visible, hint, ...: the slider's
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self._slider, name)

    def __setattr__(self, name: str, value) -> None:
        if name in ("disabled", "visible", "hint"):
            setattr(self._slider, name, value)
        else:
            super().__setattr__(name, value)
