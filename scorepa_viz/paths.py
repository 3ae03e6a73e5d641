"""Where the shipped assets live: checkpoints/ and the fixed test splits, both at the repository root."""

from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
CHECKPOINT_DIR = REPO_ROOT / "checkpoints"
TEST_SPLIT_DIR = REPO_ROOT / "data" / "test"
TEST_SPLIT_VERSION = "v3"  # the split the viewer and eval use; bump when a retrained release moves to a newer one
# v4: the compositional generator's split (same seed). The shipped checkpoints were trained on v3's
# generator, so the results of this release stay on v3; v4 is there to measure on, and to move to.
NEWEST_TEST_SPLIT = "v4"
TEST_SPLIT_SEED = 20231120  # fixed seed of the committed test splits (never used for training)


def default_checkpoint(category: str, kind: str = "score") -> Path:
    """The shipped checkpoint of a category: checkpoints/<category>.safetensors (bglobal: <category>_bglobal)."""
    suffix = "" if kind == "score" else f"_{kind}"
    return CHECKPOINT_DIR / f"{category}{suffix}.safetensors"


def test_split(category: str, version: str = TEST_SPLIT_VERSION) -> Path:
    """The fixed, versioned test split of a category (data/test/<category>_test_<version>.h5)."""
    return TEST_SPLIT_DIR / f"{category}_test_{version}.h5"
