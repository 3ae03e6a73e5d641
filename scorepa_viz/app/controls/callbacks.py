"""What each control of a session's panels does: one callback per widget, each a call of the session's API.

The session is passed in, not imported (it calls `wire_controls` while it is built). A value the
session assigns itself (`is_quiet()`) runs no callback, so showing a value never starts work.
"""

from __future__ import annotations

import time


from ...sampler_settings import CUSTOM, SamplerConfig
from .layout import knob

# Between the two halves of `show_numbers_again`: long enough that the browser applies them as two
# renders (each batch is sent after viser's ~1/60 s window and GUI-only batches apply on arrival).
REDISPLAY_S = 0.12


def show_numbers_again(session) -> None:
    """Make every number box show its control's value again: a box emptied or typed into with
    "abc" goes back to the last valid value, which the server kept and the run uses.

    The browser's box ignores input that is no number and sends nothing, so the server cannot tell
    which box is blank; and the box redraws only when its value changes. So each value is nudged by
    one step and put back, in two batches, without running callbacks.
    """
    handles = session.panels.number_boxes()
    values = [h.value for h in handles]
    for h, v in zip(handles, values):
        step = h.step if h.step else 1
        nudged = v + step if (h.max is None or v + step <= h.max) else v - step
        session.set_quietly(h, type(v)(nudged))
    session.target.flush()
    time.sleep(REDISPLAY_S)
    for h, v in zip(handles, values):
        session.set_quietly(h, v)
    session.target.flush()


def wire_controls(session) -> None:
    """Attach the callbacks of `session.panels` to `session` (a session.Session)."""
    def unless_quiet(action):
        return lambda _: None if session.is_quiet() else action()

    _wire_shape(session, unless_quiet)
    _wire_sampler(session, unless_quiet)
    _wire_run_and_display(session, unless_quiet)


def _wire_shape(session, unless_quiet) -> None:
    """The Shape folder: which shape, how the references are drawn, the camera."""
    p = session.panels
    p.gui_shape.on_update(unless_quiet(lambda: session.load_shape(int(p.gui_shape.value))))
    p.gui_shape_by_parts.on_update(unless_quiet(
        lambda: p.shape_choices and session.load_shape(p.shape_choices.get(p.gui_shape_by_parts.value, session.shape.index))))
    p.gui_random.on_click(lambda _: session.random_shape())
    p.gui_reference.on_update(lambda _: session.refresh_layout())
    p.gui_bglobal.on_update(lambda _: session.refresh_layout())
    p.gui_draw_as.on_update(lambda _: session.rebuild())
    p.gui_frame_camera.on_click(lambda _: session.stage.frame_camera(force=True))


def _wire_sampler(session, unless_quiet) -> None:
    """The Sampler folder: a knob changed mid-run restarts the run with it; N's two controls follow each other."""
    p = session.panels

    def restart_if_sampling() -> None:  # a knob changed mid-run: restart with it (cancel + join first)
        if session.sampling:
            session.sample()

    def on_knob() -> None:
        p.show_preset(session.set_quietly)
        restart_if_sampling()

    for key, handle in p.number_handles().items():
        def on_number(_, key=key, handle=handle) -> None:
            if not session.is_quiet():
                clamped(session, key, handle)
                on_knob()

        handle.on_update(on_number)

    for name, handle in p.sampler_handles.items():
        if knob(name).choices:
            handle.on_update(unless_quiet(on_knob))
    p.gui_compare.on_update(unless_quiet(restart_if_sampling))

    def on_preset() -> None:
        name = p.gui_preset.value
        if name == CUSTOM:  # not a setting of its own: the knobs stay as they are
            p.show_preset(session.set_quietly)
            return
        p.show_config(SamplerConfig.preset(session.res.category, name), session.set_quietly)
        session.notify(f"Preset: {name}", "The sampler knobs are set; press Sample to run them.")
        restart_if_sampling()

    p.gui_preset.on_update(unless_quiet(on_preset))

    def on_reset(_) -> None:
        p.show_config(session.res.initial_config(), session.set_quietly)
        for handle, value in ((p.gui_k, session.res.default_k), (p.gui_seed, 0), (p.gui_compare, False)):
            session.set_quietly(handle, value)
        session.notify("Sampler reset", "Every knob is back at its default; press Sample to run them.")
        restart_if_sampling()

    p.gui_reset.on_click(on_reset)


def _wire_run_and_display(session, unless_quiet) -> None:
    """Sample, Stop, Regenerate, the timeline, and the display knobs (playback length, traces, arrows)."""
    p = session.panels

    def on_sample(_) -> None:
        show_numbers_again(session)
        session.sample()

    p.gui_sample.on_click(on_sample)
    p.gui_stop.on_click(lambda _: session.stop())
    p.gui_regenerate.on_click(lambda _: session.regenerate())
    p.gui_timeline.on_update(unless_quiet(lambda: None if session.sampling else session.show_frame(int(p.gui_timeline.value))))
    p.gui_play.on_click(lambda _: session.toggle_play())

    for key, handle in (("speed", p.gui_speed), ("trace_len", p.gui_trace_len), ("arrow_scale", p.gui_arrow_scale)):
        def on_display(_, key=key, handle=handle) -> None:
            if session.is_quiet():
                return
            clamped(session, key, handle)
            if key == "trace_len":
                session.resize_traces(int(handle.value))
            else:
                session.show_frame(session.frame)

        handle.on_update(on_display)
    for handle in (p.gui_traces, p.gui_arrows, p.gui_poses):
        handle.on_update(lambda _: session.show_frame(session.frame))
    def on_category(_) -> None:
        wanted = p.gui_category.value
        if not session.is_quiet() and session.on_category is not None and wanted != session.res.category:
            session.on_category(wanted)

    p.gui_category.on_update(on_category)

    def on_failed(_) -> None:
        with session.drawing:
            if session.revealed and session.scores:
                session.stage.mark_scores(session.scores)

    p.gui_failed.on_update(on_failed)

    def on_present(_) -> None:
        session.present(bool(p.gui_present.value))

    p.gui_present.on_update(on_present)
    for handle in (p.gui_caption, p.gui_equation):  # captures turn the caption off quietly and draw it themselves
        handle.on_update(lambda _: None if session.is_quiet() else session.show_frame(session.frame))


def clamped(session, key: str, handle):
    """The handle's value clamped to its knob's range; tells the user when it had to change."""
    spec = knob(key)
    value, changed = spec.clamp(handle.value)
    if changed:
        session.set_quietly(handle, value)
        lo, hi = (int(spec.lo), int(spec.hi)) if spec.integer else (spec.lo, spec.hi)
        session.notify(f"{spec.label} out of range", f"{spec.label} must be in [{lo}, {hi}]; using {value}.")
    return value
