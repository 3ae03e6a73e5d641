"""Links that reproduce a run: the state a tab opens with, read from the CLI and from the URL's query string.

A link is the viewer's address with the run in its query string, spelled as the CLI spells it:

    http://127.0.0.1:8080/?shape=12&seed=3&samples=4&compare=1&autostart=1&sampler=fpc&sampler.steps=500

`LinkState` is that state; `to_query` / `from_query` turn it into a query string and back. A tab opens
with the CLI's state (`scorepa-viz --shape 12 ... --autostart`), then the URL's on top of it.

Reading the URL. viser's client opens its websocket at "/" whatever the page's query string, and viser
has no API for the page's address. Its GUI does render raw HTML (`add_html`), so a hidden probe writes
`location.href` into the tab's localStorage, and the server reads it back through viser's own
`client.local_storage.get_item` (which prefixes keys with "viser-user:"). The same HTML panel holds the
"Copy link" button (the clipboard is the browser's; a viser button runs on the server).
"""

from __future__ import annotations

import html
import json
import threading
import time
from dataclasses import dataclass, field, fields, replace
from urllib.parse import parse_qsl, urlencode, urlsplit

import viser

from ..constants import MAX_SAMPLES
from ..sampler_settings import SAMPLER_KNOBS, SamplerConfig
from .controls.layout import SEED_MAX

URL_KEY = "scorepa-url"  # our localStorage key (viser stores it as "viser-user:scorepa-url")
DPR_KEY = "scorepa-dpr"  # the tab's devicePixelRatio, written by the same probe (Stage.device_pixel_ratio)
TRUE = ("1", "true", "yes", "on")
FALSE = ("0", "false", "no", "off", "")


@dataclass(frozen=True)
class LinkState:
    """What a tab opens with: a test shape, the run's seed, K, PC vs FPC, the sampler knobs, and whether to start.

    None leaves the viewer's default. sampler: SamplerConfig field -> value (only the given ones).
    """

    shape: int | None = None
    seed: int | None = None
    samples: int | None = None
    compare: bool | None = None
    present: bool | None = None  # presentation mode
    autostart: bool = False
    sampler: dict[str, object] = field(default_factory=dict)

    def over(self, base: "LinkState") -> "LinkState":
        """This state's given values on top of `base`'s (the URL over the CLI)."""
        given = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("sampler", "autostart")
                 and getattr(self, f.name) is not None}
        return replace(base, **given, autostart=base.autostart or self.autostart,
                       sampler={**base.sampler, **self.sampler})

    def config(self, base: SamplerConfig) -> SamplerConfig:
        """`base` with this state's sampler knobs."""
        return replace(base, **self.sampler)


def to_query(state: LinkState) -> str:
    """The query string (no "?") of `state`: shape, seed, samples, compare, autostart, sampler, sampler.<knob>."""
    items: list[tuple[str, str]] = []
    for key in ("shape", "seed", "samples"):
        value = getattr(state, key)
        if value is not None:
            items.append((key, str(int(value))))
    if state.compare is not None:
        items.append(("compare", "1" if state.compare else "0"))
    if state.present:
        items.append(("present", "1"))
    if state.autostart:
        items.append(("autostart", "1"))
    for name in (f.name for f in fields(SamplerConfig)):
        if name in state.sampler:
            key = "sampler" if name == "sampler" else f"sampler.{name}"
            value = state.sampler[name]
            items.append((key, _spell(value)))
    return urlencode(items, safe=".")


def _spell(value) -> str:
    """A knob's value as the link spells it: short, and read back exactly."""
    if isinstance(value, str) or isinstance(value, (int, bool)):
        return str(value)
    short = f"{value:g}"
    return short if float(short) == value else repr(float(value))


def from_query(query: str) -> tuple[LinkState, list[str]]:
    """(the state a query string asks for, one message per key or value that was ignored).

    Accepts a whole URL too. Values are checked against SAMPLER_KNOBS; a bad one is reported, not applied.
    """
    if "?" in query or "://" in query:
        query = urlsplit(query).query
    values: dict = {}
    sampler: dict[str, object] = {}
    problems: list[str] = []
    for key, raw in parse_qsl(query, keep_blank_values=True):
        key = key.replace("-", "_").replace("sampler_", "sampler.", 1) if key.startswith("sampler") else key
        try:
            if key in ("shape", "seed", "samples"):
                values[key] = _whole_number(key, raw)
            elif key in ("compare", "autostart", "present"):
                if raw.lower() not in TRUE + FALSE:
                    raise ValueError(f"must be one of {', '.join(TRUE[:2])} or {', '.join(FALSE[:2])}")
                values[key] = raw.lower() in TRUE
            elif key == "sampler" or key.startswith("sampler."):
                name = "sampler" if key == "sampler" else key.split(".", 1)[1]
                knob = SAMPLER_KNOBS.get(name)
                if knob is None:
                    problems.append(f"unknown sampler knob {name!r}")
                    continue
                value = raw if knob.choices else int(raw) if knob.integer else float(raw)
                knob.check(name, value)
                sampler[name] = value
            elif key == "fixedDpr":  # viser's own client setting (headless recording sets it)
                continue
            else:
                problems.append(f"unknown link parameter {key!r}")
        except ValueError as e:
            problems.append(f"{key}={raw!r}: {e}")
    return LinkState(**values, sampler=sampler), problems


def _whole_number(key: str, raw: str) -> int:
    """A link's shape, seed or samples, range-checked (the shape's upper end is the data's: apply_state checks it)."""
    value = int(raw)
    lo, hi = {"shape": (0, None), "seed": (0, SEED_MAX), "samples": (1, MAX_SAMPLES)}[key]
    if value < lo or (hi is not None and value > hi):
        raise ValueError(f"must be >= {lo}" if hi is None else f"must be in [{lo}, {hi}]")
    return value


def current_state(session) -> LinkState:
    """The state that reproduces `session`'s current run settings (shape, seed, K, compare, every knob)."""
    p = session.panels
    config = p.sampler_config()
    return LinkState(shape=session.shape.index if session.shape is not None else int(p.gui_shape.value),
                     seed=int(p.gui_seed.value), samples=int(p.gui_k.value), compare=bool(p.gui_compare.value),
                     present=bool(p.gui_present.value) or None, autostart=True,
                     sampler={f.name: getattr(config, f.name) for f in fields(SamplerConfig)})


def apply_state(session, state: LinkState) -> None:
    """Show `state` in `session` (shape, seed, K, compare, knobs), and sample when it says autostart.

    Raises ValueError for values out of range (the caller reports them).
    """
    p = session.panels
    if state.present is not None and state.present != p.gui_present.value:
        session.present(state.present)
    if state.shape is not None:
        n = len(session.res.shapes)
        if not 0 <= state.shape < n:
            raise ValueError(f"shape must be in [0, {n - 1}], got {state.shape}")
        if session.shape is None or session.shape.index != state.shape:
            session.load_shape(state.shape)
    config = state.config(p.sampler_config())
    if state.autostart:
        session.sample(config=config, k=state.samples, seed=state.seed, compare=state.compare)
        return
    p.show_config(config, session.set_quietly)
    for handle, value in ((p.gui_k, state.samples), (p.gui_seed, state.seed), (p.gui_compare, state.compare)):
        if value is not None:
            session.set_quietly(handle, value)


class Links:
    """The Link folder of one tab: the link that reproduces its run, a Copy link button, and the URL it was opened at."""

    def __init__(self, session, start: LinkState | None = None, read_url: bool = True, url_timeout: float = 15.0):
        self.session = session
        self.start = start or LinkState()
        self.page_url: str | None = None  # the tab's address, once read (None: not known)
        self.applied: LinkState | None = None  # the state the tab opened with
        self.ready = threading.Event()  # set once the opening state has been applied
        gui = session.target.gui
        with gui.add_folder("Link", expand_by_default=False):
            self.gui_link = gui.add_html("")
        self.refresh()
        p = session.panels
        for handle in (p.gui_shape, p.gui_k, p.gui_seed, p.gui_compare, p.gui_present,
                       *p.sampler_handles.values()):
            handle.on_update(lambda _: self.refresh())
        if read_url and isinstance(session.target, viser.ClientHandle):
            threading.Thread(target=self._open, args=(url_timeout,), daemon=True,
                             name=f"scorepa-link-{session.target.client_id}").start()
        else:
            self._apply(self.start)

    @property
    def query(self) -> str:
        return to_query(current_state(self.session))

    def link(self) -> str:
        """The full link when the tab's address is known, else the query string alone ("?...")."""
        base = "" if self.page_url is None else self.page_url.split("?", 1)[0].split("#", 1)[0]
        return f"{base}?{self.query}"

    def refresh(self) -> None:
        """Rewrite the link panel for the current settings."""
        if self.session.closed:
            return
        query = self.query
        # The probe stores the page's address for the server to read (see the module docstring).
        probe = (f'<img src="data:," alt="" style="display:none" '
                 f'onerror="localStorage.setItem(\'viser-user:{URL_KEY}\', location.href); '
                 f'localStorage.setItem(\'viser-user:{DPR_KEY}\', String(devicePixelRatio))">')
        copy_js = html.escape(f"navigator.clipboard.writeText(location.origin + location.pathname + "
                              f"{json.dumps('?' + query)}); this.textContent = 'Copied';", quote=True)
        self.gui_link.content = (
            f'<div style="font-size:0.8em">{probe}'
            f'<button type="button" data-scorepa="copy-link" onclick="{copy_js}" '
            f'style="padding:0.2em 0.8em;margin-bottom:0.4em">Copy link</button>'
            f'<div data-scorepa="link" style="word-break:break-all;font-family:monospace">'
            f'{html.escape(self.link())}</div></div>')

    def _open(self, timeout: float) -> None:
        """Read the tab's address (the probe writes it when the panel renders), then apply the opening state."""
        client: viser.ClientHandle = self.session.target
        deadline = time.monotonic() + timeout
        url = None
        while url is None and time.monotonic() < deadline and not self.session.closed:
            try:
                url = client.local_storage.get_item(URL_KEY, timeout=5.0)
            except (RuntimeError, TimeoutError):  # gone, or storage blocked: open with the CLI's state
                break
            if url is None:
                time.sleep(0.1)
        state = self.start
        self._read_pixel_ratio(client)
        if url:
            self.page_url = url
            try:
                client.local_storage.remove_item(URL_KEY)  # a reload must read its own address
            except Exception:
                pass
            from_url, problems = from_query(url)
            if problems:
                self.session.notify("Link not fully applied", "; ".join(problems), error=True)
            state = from_url.over(self.start)
        self._apply(state)

    def _read_pixel_ratio(self, client: viser.ClientHandle) -> None:
        """The tab's device pixels per CSS pixel, for the caption's height (labels are sized in CSS
        pixels, the canvas reports device pixels); 1 when the probe could not say."""
        try:
            ratio = float(client.local_storage.get_item(DPR_KEY, timeout=2.0) or 1.0)
        except (RuntimeError, TimeoutError, ValueError):
            return
        if 0.25 <= ratio <= 8:
            self.session.stage.device_pixel_ratio = ratio

    def _apply(self, state: LinkState) -> None:
        if not self.session.closed:
            try:
                apply_state(self.session, state)
            except ValueError as e:
                self.session.notify("Link not applied", str(e), error=True)
        self.applied = state
        self.refresh()
        self.ready.set()
