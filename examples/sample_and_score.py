"""Sample K assemblies of a test chair with FPC and score them, without the browser.

    python examples/sample_and_score.py --category chair --shape 12 --samples 4 --seed 0
"""

from __future__ import annotations

from typing import Literal

import torch
import tyro

from scorepa_viz import (SamplerConfig, ShapeFile, assemble_steps, assembly_metrics, collate, default_checkpoint,
                         load_checkpoint, pose6_to_pose7, qds_wqds, test_split)


def main(category: Literal["chair", "table", "lamp"] = "chair", shape: int = 12, samples: int = 4, seed: int = 0,
         sampler: str = "fpc") -> None:
    """Sample and score.

    Args:
        category: chair, table or lamp.
        shape: index into the fixed test split.
        samples: K assemblies.
        seed: seed of the shuffle and of the initial noise.
        sampler: fpc, pc, fpc-nodecay or ode (its knobs: the category's defaults).
    """
    model = load_checkpoint(default_checkpoint(category), category=category).model
    record = ShapeFile(test_split(category))[shape]
    batch = collate([record], shuffle=True, generator=torch.Generator().manual_seed(seed))
    config = SamplerConfig.for_category(category, sampler=sampler)

    # The sampler is a generator: every update arrives as a Step record; keep what you need.
    sigmas, last = [], None
    for step in assemble_steps(model, batch, config, samples, torch.Generator().manual_seed(seed)):
        sigmas.append(step.sigma)
        last = step
    print(f"{record.shape_id}: {record.num_parts} parts, {len(sigmas)} updates, "
          f"sigma {sigmas[0]:.2f} -> {sigmas[-1]:.4f}, last phase {last.phase}")

    pred7 = pose6_to_pose7(last.x_mean)  # (K, P, 7): translation + quaternion wxyz
    m = assembly_metrics(batch.part_pcs[0], pred7, batch.poses7[0], batch.geo_part_ids[0],
                         batch.contact_points[0], batch.valid[0], sym=batch.sym[0])
    for k in range(samples):
        print(f"sample {k}: SCD {m.scd[k]:.5f}  PA {100 * m.part_correct[k].sum() / m.n_parts:.1f}%  "
              f"CA {100 * m.ca[k]:.1f}%")
    qds, wqds = qds_wqds(m.scd_between, m.ca)
    print(f"QDS {qds:.3e}  WQDS {wqds:.3e}")


if __name__ == "__main__":
    tyro.cli(main, description=__doc__)
