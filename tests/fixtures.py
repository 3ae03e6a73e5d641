"""Helpers shared by the test modules: hand-made four-part chairs, a tiny score net, an assembling
stand-in model, the viewer's resources over them, and a button click from Python."""

from __future__ import annotations

import numpy as np
import torch
import trimesh
import viser

from scorepa_viz.app import Resources, Session
from scorepa_viz.data.process import ShapeRecord, compute_contact_points
from scorepa_viz.model import ModelConfig, ScoreNet


def make_records(n: int = 3, points: int = 64, meshes: bool = True) -> list[ShapeRecord]:
    """n four-part chairs (seat, back, two equivalent legs), `points` points per part."""
    rng = np.random.default_rng(0)
    boxes = [((1.0, 0.1, 1.0), (0.0, 0.0, 0.0), 0), ((1.0, 0.8, 0.1), (0.0, 0.45, -0.45), 1),
             ((0.1, 0.5, 0.1), (-0.45, -0.3, 0.45), 2), ((0.1, 0.5, 0.1), (0.45, -0.3, 0.45), 2)]
    records = []
    for i in range(n):
        pcs, poses, mesh_list = [], [], []
        for extents, centre, _ in boxes:
            box = trimesh.creation.box(extents=extents)
            pcs.append(trimesh.sample.sample_surface(box, points, seed=rng)[0].astype(np.float32))
            mesh_list.append((box.vertices.astype(np.float32), box.faces.astype(np.int32)))
            poses.append([centre[0], centre[1] + 0.05 * i, centre[2], 1.0, 0.0, 0.0, 0.0])
        pcs, poses = np.stack(pcs), np.asarray(poses, dtype=np.float32)
        records.append(ShapeRecord(f"fake_{i}", "chair", pcs, poses, np.array([b[2] for b in boxes], np.int32),
                                   compute_contact_points(pcs, poses), mesh_list if meshes else None,
                                   ["seat", "back", "leg", "leg"]))
    return records


def tiny_model() -> ScoreNet:
    with torch.random.fork_rng():
        torch.manual_seed(0)
        return ScoreNet(ModelConfig(feat_len=16, pointnet_channels=(16, 32), encoder_points=32)).eval()


class AssemblingModel:
    """A stand-in for a trained network whose samples land near the ground truth (for pictures).

    The exact score of poses ~ N(gt, VAR I) diffused by the VE SDE: (gt - x) / (VAR + sigma_t^2).
    It recognises the shapes it was built with from their part clouds.
    """

    VAR = 0.1  # keeps the last Euler-Maruyama step stable even for N ~ 10

    class Cond:
        def __init__(self, gt6: torch.Tensor):
            self.gt6 = gt6  # (B, P, 6)

        def repeat(self, k: int) -> "AssemblingModel.Cond":
            return AssemblingModel.Cond(self.gt6.repeat_interleave(k, dim=0))

    def __init__(self, records: list[ShapeRecord]):
        from scorepa_viz.geometry import pose7_to_pose6
        from scorepa_viz.sde import VESDE

        self.sde = VESDE()
        self.shapes = [(torch.from_numpy(r.part_pcs), pose7_to_pose6(torch.from_numpy(r.part_poses))) for r in records]

    def condition(self, part_pcs: torch.Tensor, instance: torch.Tensor, valid: torch.Tensor) -> "AssemblingModel.Cond":
        gt6 = next(gt for pcs, gt in self.shapes if pcs.shape == part_pcs.shape[1:] and torch.equal(pcs, part_pcs[0]))
        return AssemblingModel.Cond(gt6[None])

    def score(self, x: torch.Tensor, t: torch.Tensor, cond: "AssemblingModel.Cond") -> torch.Tensor:
        return (cond.gt6 - x) / (self.VAR + self.sde.marginal_std(t)[:, None, None] ** 2)


def tiny_resources(assembling: bool = False, category: str = "chair", **kw) -> Resources:
    """Three fake chairs with the tiny untrained ScoreNet, or with the AssemblingModel stand-in
    (shown as `category`'s, for the category selector)."""
    records = make_records()
    model = AssemblingModel(records) if assembling else tiny_model()
    return Resources(category, records, model, "tiny test model", **kw)


def click(button: viser.GuiButtonHandle) -> None:
    button.value = True  # runs the on_click callbacks in this thread, like a browser click


def small_run(session: Session, steps: int = 5, final: int = 3, k: int = 2) -> None:
    p = session.panels
    p.gui_steps.value, p.gui_final_corrector_steps.value, p.gui_k.value = steps, final, k


