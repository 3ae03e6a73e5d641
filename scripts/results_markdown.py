"""Print the evaluation JSONs (scorepa-viz eval --json-out) as Markdown tables for the README.

    python scripts/results_markdown.py docs/results/chair_table1.json ...
"""

import json
import sys


def main(paths: list[str]) -> None:
    print("| file | method | shapes | K | SCD | PA % | CA % | QDS (1e-5) | WQDS (1e-4) | s / shape |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for path in paths:
        with open(path) as f:
            data = json.load(f)
        for r in data["results"]:
            print(f"| `{path.split('/')[-1]}` | {r['method']} | {r['shapes']} | {r['samples']} | {r['scd']:.4f} | "
                  f"{r['pa']:.2f} | {r['ca']:.2f} | {r['qds'] * 1e5:.3f} | {r['wqds'] * 1e4:.3f} | "
                  f"{r['seconds_per_shape']:.2f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
