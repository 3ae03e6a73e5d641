"""Small tmpfs mounts for the full-disk and read-only cases. Mounting needs root: without it these
tests fail with the reason, never skip."""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest


def needs_root() -> None:
    if os.geteuid() != 0:
        pytest.fail("the disk-full and read-only cases mount a small tmpfs, which needs root "
                    "(`mount -t tmpfs -o size=64k tmpfs DIR`); run the tests as root")


@contextmanager
def tmpfs(folder: Path, size: str) -> Iterator[Path]:
    """`folder` (made if missing) as a tmpfs of `size` ("64k", "5m") while the block runs."""
    needs_root()
    folder.mkdir(parents=True, exist_ok=True)
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)], check=True)
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=False)
