"""`python -m scorepa_viz ...` is the `scorepa-viz` command (quiet about an early Ctrl-C, see launch.py)."""

from scorepa_viz.launch import entrypoint

if __name__ == "__main__":
    entrypoint()
