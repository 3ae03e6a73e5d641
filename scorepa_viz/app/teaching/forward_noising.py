"""The Forward noising folder of a session: the ground truth noised to a chosen σ, and the network's answer.

Two assemblies in a row in front of the ground truth: the truth noised by the SDE's perturbation
kernel, x_t = x_0 + σ z (the 6-D pose the sampler moves: translation, then Euler angles), and the
network's one-step denoised estimate x̂_0 = x_t + σ² S(x_t, t) beside it. Sliding σ keeps the same
unit noise z, so the noised copy moves along one straight line and the estimate shows what the
network makes of each point on it; the read-out gives both errors and the training loss of that
draw. This is the training objective, made visible. The math is `scorepa_viz.noising`'s.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import viser

from ... import noising
from ...geometry import pose6_to_pose7, pose7_to_pose6
from ..scene import nodes as sc

FRONT = sc.LANE_GAP  # the row's distance in front of the ground truth (+z, towards the camera)
MIN_LOG_SIGMA = -2.0  # σ = 0.01: the scale where a part's exact place is decided
NOISED_LABEL = "noised truth x_t = x_0 + σ z"
ESTIMATE_LABEL = "one-step estimate x̂_0 = x_t + σ² S(x_t, t)"


def sigma_marks(top: float) -> tuple[tuple[float, str], ...]:
    """Slider marks on a log10 σ axis, labelled with σ itself."""
    return tuple((float(e), f"{10.0 ** e:g}") for e in (-2, -1, 0) if e < top) + ((round(top, 2), f"{10 ** top:.1f}"),)


class ForwardNoising:
    """The folder, its two assemblies (`nodes`: noised, estimate) and their last `result` (a noising.OneStep)."""

    def __init__(self, session):
        self.session = session
        self.sde = session.sde
        gui = session.target.gui
        top = math.log10(self.sde.prior_std())
        self.seed = 0
        self.nodes: list[sc.AssemblyNodes] = []
        self._ground: viser.GridHandle | None = None
        self._z: torch.Tensor | None = None
        self._z_key: tuple | None = None
        self.result: noising.OneStep | None = None
        with gui.add_folder("Forward noising", expand_by_default=False):
            self.gui_show = gui.add_checkbox(
                "Noise the ground truth", False,
                hint="Draw the truth noised by the SDE's kernel to σ, and the network's one-step estimate beside it")
            self.gui_log_sigma = gui.add_slider("log₁₀ σ", min=MIN_LOG_SIGMA, max=round(top, 2), step=0.01,
                                                initial_value=0.0, marks=sigma_marks(top),
                                                hint="The noise level of the training objective (σ(t) of the VE SDE)")
            self.gui_new_noise = gui.add_button("New noise z", icon=viser.Icon.REFRESH,
                                                hint="Draw another unit noise z (the same z is kept while σ slides)")
            self.gui_readout = gui.add_markdown("Shows x_t = x_0 + σ z and x̂_0 = x_t + σ² S(x_t, t).")
        self.gui_show.on_update(lambda _: self.refresh(frame=True))
        self.gui_log_sigma.on_update(lambda _: self.refresh())
        self.gui_new_noise.on_click(lambda _: self.new_noise())
        session.panels.gui_draw_as.on_update(lambda _: self.refresh(rebuild=True))

    @property
    def sigma(self) -> float:
        return float(10.0 ** float(self.gui_log_sigma.value))

    def new_noise(self) -> None:
        self.seed += 1
        self.refresh()

    def refresh(self, rebuild: bool = False, frame: bool = False) -> None:
        """Redraw for the current shape and σ (`rebuild`: new nodes, e.g. meshes <-> clouds; `frame`: aim the camera)."""
        s = self.session
        with s.drawing, s.target.atomic():  # the session's drawing lock: scrubbing and loading a shape take it too
            if not self.gui_show.value or s.shape is None or s.closed:
                self._remove()
                self.gui_readout.content = "Shows x_t = x_0 + σ z and x̂_0 = x_t + σ² S(x_t, t)."
                if frame and s.shape is not None and not s.closed:  # unticked: the samples' framing comes back
                    s.stage.frame_camera(force=True)
                return
            if rebuild or not self.nodes or self.nodes[0].root != self._root(s.shape, 0):
                self._build(s.shape)
            self.result = self._compute(s.shape)
            self._draw(self.result)
        if frame:
            self._frame_camera()

    def compute(self, sigma: float) -> noising.OneStep:
        """The noising of the current shape's truth to `sigma` with this folder's noise (for tests and scripts)."""
        return self._compute(self.session.shape, sigma)

    # -- math in, nodes out ------------------------------------------------------------------------------
    def _compute(self, shape, sigma: float | None = None) -> noising.OneStep:
        sigma = self.sigma if sigma is None else sigma
        valid = shape.valid  # (1, P)
        x0 = pose7_to_pose6(torch.from_numpy(shape.gt_pose7).to(torch.float32))[None]  # (1, P, 6)
        key = (shape.index, id(shape), self.seed)
        if self._z_key != key:
            self._z = noising.unit_noise(valid, torch.Generator().manual_seed(self.seed))
            self._z_key = key
        model = self.session.res.model
        with torch.inference_mode():
            return noising.one_step(lambda x, t: model.score(x, t, shape.cond), self.sde, x0, valid, sigma, self._z)

    def _draw(self, r: noising.OneStep) -> None:
        noised, estimate = (pose6_to_pose7(x[0]).numpy().astype(np.float32) for x in (r.x_t, r.x0_hat))
        self.nodes[0].set_poses(noised)
        self.nodes[1].set_poses(estimate)
        sigma, t = float(r.sigma[0]), float(r.t[0])
        self.nodes[0].label.text = f"{NOISED_LABEL}\nσ = {sigma:.3g} · t = {t:.3f}"
        self.nodes[1].label.text = ESTIMATE_LABEL
        valid = self.session.shape.valid
        x0 = r.x_t - sigma * r.z
        (tn, rn), (te, re) = (noising.pose_error(x, x0, valid) for x in (r.x_t, r.x0_hat))
        parts = int(valid.sum())
        self.gui_readout.content = "\n".join((
            f"σ = **{sigma:.3g}** (t = {t:.3f})",
            "",
            "| RMS error to the truth | translation | angles (rad) |", "|---|---|---|",
            f"| noised x_t | {float(tn[0]):.3f} | {float(rn[0]):.3f} |",
            f"| estimate x̂_0 | {float(te[0]):.3f} | {float(re[0]):.3f} |",
            "",
            f"Training loss of this draw ‖σ S + z‖² = {float(r.loss[0]):.3g} "
            f"({float(r.loss[0]) / max(6 * parts, 1):.3g} per coordinate; 0 when x̂_0 = x_0)."))

    def _root(self, shape, i: int) -> str:
        return f"/noising/{shape.index}/{('noised', 'estimate')[i]}"

    def _build(self, shape) -> None:
        self._remove()
        scene, as_mesh = self.session.scene, self.session.stage.as_mesh()
        for i, label in enumerate((NOISED_LABEL, ESTIMATE_LABEL)):
            self.nodes.append(sc.AssemblyNodes(scene, self._root(shape, i), (-sc.SPACING + i * sc.SPACING, 0.0, FRONT),
                                               shape.geoms, shape.colors, as_mesh, label, label_y=shape.label_y))
        self._ground = scene.add_grid("/noising/ground", width=2 * sc.SPACING + 2.0, height=3.0, plane="xz",
                                      cell_size=0.25, section_size=1.0,
                                      position=(-sc.SPACING / 2, shape.ground_y, FRONT))

    def _remove(self) -> None:
        for nodes in self.nodes:
            nodes.remove()
        self.nodes = []
        if self._ground is not None:
            self._ground.remove()
            self._ground = None

    def _frame_camera(self) -> None:
        """Look at the truth and the noising row in front of it (a client's camera; the server's initial one)."""
        if not self.gui_show.value:
            return
        centre = np.array([-sc.SPACING / 2, 0.0, FRONT / 2])
        position = centre + np.array([0.6, 2.4, 4.6])
        target = self.session.target
        if isinstance(target, viser.ClientHandle):
            target.camera.position = position  # position first: the client moves look-at with it
            target.camera.look_at = centre
        else:
            target.initial_camera.position = position
            target.initial_camera.look_at = centre
