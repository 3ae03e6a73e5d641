"""Sample K assemblies of a test chair with FPC and score them, without the browser.

    python examples/sample_and_score.py --category chair --shape 12 --samples 4 --seed 0
"""

from __future__ import annotations

import argparse

import torch

from scorepa_viz.assemble import assemble_steps
from scorepa_viz.checkpoint import load_checkpoint
from scorepa_viz.data.dataset import collate
from scorepa_viz.data.h5format import ShapeFile
from scorepa_viz.geometry import pose6_to_pose7
from scorepa_viz.metrics import assembly_metrics, qds_wqds
from scorepa_viz.paths import default_checkpoint, test_split
from scorepa_viz.samplers import SamplerConfig, default_snr


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--category", default="chair", choices=["chair", "table", "lamp"])
    ap.add_argument("--shape", type=int, default=12, help="index into the fixed test split")
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sampler", default="fpc", choices=["fpc", "pc", "fpc-nodecay", "ode"])
    args = ap.parse_args()

    model = load_checkpoint(default_checkpoint(args.category), category=args.category).model
    record = ShapeFile(test_split(args.category))[args.shape]
    batch = collate([record], shuffle=True, generator=torch.Generator().manual_seed(args.seed))
    config = SamplerConfig(sampler=args.sampler, snr=default_snr(args.category))

    # The sampler is a generator: every update arrives as a Step record; keep what you need.
    sigmas, last = [], None
    for step in assemble_steps(model, batch, config, args.samples, torch.Generator().manual_seed(args.seed)):
        sigmas.append(step.sigma)
        last = step
    print(f"{record.shape_id}: {record.num_parts} parts, {len(sigmas)} updates, "
          f"sigma {sigmas[0]:.2f} -> {sigmas[-1]:.4f}, last phase {last.phase}")

    pred7 = pose6_to_pose7(last.x_mean)  # (K, P, 7): translation + quaternion wxyz
    m = assembly_metrics(batch.part_pcs[0], pred7, batch.poses7[0], batch.geo_part_ids[0],
                         batch.contact_points[0], batch.valid[0], sym=batch.sym[0])
    for k in range(args.samples):
        print(f"sample {k}: SCD {m.scd[k]:.5f}  PA {100 * m.part_correct[k].sum() / m.n_parts:.1f}%  "
              f"CA {100 * m.ca[k]:.1f}%")
    qds, wqds = qds_wqds(m.scd_between, m.ca)
    print(f"QDS {qds:.3e}  WQDS {wqds:.3e}")


if __name__ == "__main__":
    main()
