"""How well a Score-PA checkpoint denoises at each noise level: the diagnostic behind log-std time sampling.

    python scripts/denoise_probe.py --category chair [--checkpoint checkpoints/chair.safetensors] [--shapes 32]

For each sigma_t it perturbs the test shapes' poses once and prints the DSM loss ||sigma_t S + z||^2
(summed over parts and the 6 pose dimensions, mean over shapes; a network that outputs 0 scores
about 6 x the mean part count), split into translation and rotation dimensions, and the median
translation error before and after the one-step denoise Q + sigma_t^2 S.
"""

from __future__ import annotations

import argparse

import torch

from scorepa_viz.checkpoint import load_checkpoint
from scorepa_viz.data.dataset import collate
from scorepa_viz.data.h5format import ShapeFile
from scorepa_viz.paths import default_checkpoint, test_split

SIGMAS = (0.01, 0.03, 0.1, 0.3, 1.0, 3.0)


@torch.no_grad()
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--category", default="chair", choices=("chair", "table", "lamp"))
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--shapes", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    model = load_checkpoint(args.checkpoint or default_checkpoint(args.category), category=args.category).model.eval()
    f = ShapeFile(test_split(args.category), category=args.category, load_meshes=False)
    gen = torch.Generator().manual_seed(args.seed)
    batch = collate([f[i] for i in range(min(args.shapes, len(f)))], shuffle=True, generator=gen)
    cond = model.condition(batch.part_pcs, batch.instance, batch.valid)
    valid = batch.valid[..., None]
    print(f"{'sigma_t':>8}{'t':>9}{'loss':>8}{'(trans':>8}{'rot)':>7}{'trans err in':>14}{'-> denoised':>13}")
    for sigma in SIGMAS:
        t = model.sde.time_of_std(torch.full((batch.valid.shape[0],), sigma, dtype=torch.float64)).float()
        q, z, _ = model.sde.perturb(batch.poses6, t, gen)
        q = torch.where(valid, q, torch.zeros_like(q))
        score = model.score(q, t, cond)
        per_dim = (sigma * score + z) ** 2 * valid
        before = (q - batch.poses6)[..., :3].norm(dim=-1)[batch.valid]
        after = (q + sigma**2 * score - batch.poses6)[..., :3].norm(dim=-1)[batch.valid]
        print(f"{sigma:>8.2f}{float(t[0]):>9.4f}{float(per_dim.sum((1, 2)).mean()):>8.2f}"
              f"{float(per_dim[..., :3].sum((1, 2)).mean()):>8.1f}{float(per_dim[..., 3:].sum((1, 2)).mean()):>7.1f}"
              f"{float(before.median()):>14.4f}{float(after.median()):>13.4f}")
    print(f"(a network that outputs 0 scores ~{6 * float(batch.valid.sum(1).float().mean()):.1f})")


if __name__ == "__main__":
    main()
