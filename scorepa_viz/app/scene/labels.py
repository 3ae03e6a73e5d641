"""What the scene's labels and read-out say, and how large the labels are drawn (presentation mode off and on)."""

from __future__ import annotations

# What the parts' poses are, said under the read-out (Teaching aids > Poses shown switches them).
POSES_SHOWN = {False: "*Shown: each update's noise-free mean x̄, the state before the update adds its noise.*",
               True: "*Shown: the SDE's state x itself, noise included.*"}

# Label sizes against viser's default (a 12 px em), off / on in presentation mode: caption 19 / 26 px
# (wrapped narrower), the assemblies' labels 10 / 24 px (with shorter lines: `score_label`).
CAPTION_SCALE = {False: 1.6, True: 2.2}
CAPTION_CHARS = {False: 72, True: 44}
LABEL_SCALE = {False: 0.8, True: 2.0}
# The follow-in view's labels shrink with the assemblies, down to this share of their size (the
# noisy start, drawn at a third of the layout's size, has nothing to label yet).
LABEL_ZOOM_MIN = 0.3
LABEL_EM_PX = 12.0  # viser's screen-sized label: a 12 CSS px em at font_screen_scale 1, whatever the canvas
LINE_EM = 1.25  # a label's line, in em
RESULT_LINES = 3  # a sample's label on the result (score_label): its name, then two lines of metrics
CAPTION_GAP_EM = 0.6  # between the labels' top and the caption's bottom, in the caption's em


def caption_rise(lines: int, presenting: bool, label_zoom: float, px_per_unit: float) -> float:
    """How far above the assemblies' label anchors the caption's bottom sits, in shape units.

    Over labels of max(lines, RESULT_LINES) lines at their on-screen size, turned into shape units
    by px_per_unit (the CSS pixels per unit at the layout's depth): the caption stays put when the
    scores come in, and never touches them (a fourth line, the failed contacts, lifts it).
    """
    label_px = max(lines, RESULT_LINES) * LINE_EM * LABEL_EM_PX * LABEL_SCALE[presenting] * label_zoom
    return (label_px + CAPTION_GAP_EM * LABEL_EM_PX * CAPTION_SCALE[presenting]) / px_per_unit


REF_LABELS = {"gt": "ground truth", "input": "input parts (canonical frames)"}  # B-Global's says its metrics


def ref_label(text: str, compact: bool) -> str:
    """A reference's label (ground truth, input parts, B-Global with its metrics); compact
    (presentation mode): no parenthesis, no SCD, PA and CA each on its own line, as `score_label`."""
    if not compact:
        return text
    first, *rest = text.split("\n")
    lines = [first.split(" (")[0]] + [part for line in rest if not line.startswith("SCD") for part in line.split(" · ")]
    return "\n".join(lines)


def score_label(name: str, scd: float, pa: float, ca: float, failed: int, compact: bool) -> str:
    """A sample's label on the result: its name ("★ best · sample 1"), SCD, PA and CA (shares in
    [0, 1]) and how many contacts failed (drawn in red), 0 for none or not shown.

    compact (presentation mode): the labels are twice as large, so they say less per line (no SCD,
    which the metrics table has; PA and CA each on its own line) and six columns of them still fit
    side by side at 1280 x 720.
    """
    pa_text, ca_text = f"PA {100 * pa:.0f}%", f"CA {100 * ca:.0f}%"
    if compact:
        lines = [name.replace("★ best · ", "★ "), pa_text, ca_text] + [f"{failed} failed"] * (failed > 0)
    else:
        lines = [name, f"SCD {scd:.4f}", f"{pa_text} · {ca_text}"]
        lines += [f"{failed} failed contact{'s' * (failed > 1)} (red)"] * (failed > 0)
    return "\n".join(lines)
