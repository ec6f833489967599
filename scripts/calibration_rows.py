"""The rows of docs/calibration.md's premise table, from `prefevo calibrate --json` files.

Usage: ``python scripts/calibration_rows.py docs/calibration/*.json``
"""

from __future__ import annotations

import json
import sys


def main() -> None:
    print("| world | arm | g150 reached | g150 median dEnd | g300 reached | g300 median dEnd |")
    print("|---|---|---|---|---|---|")
    learn = []
    for path in sys.argv[1:]:
        with open(path) as f:
            table = json.load(f)
        name = table["world"]["name"]
        for arm, per_budget in table["search"].items():
            cells = " | ".join(
                f"{per_budget[b]['reached']:.0%} of {per_budget[b]['n']} | "
                f"{per_budget[b]['median_d_end']:.2f}"
                for b in ("150", "300")
            )
            print(f"| {name} | {arm} | {cells} |")
        model = table["learnability"]
        learn.append(
            f"| {name} | "
            + " | ".join(
                "/".join(f"{model[c][m]:.2f}" for m in ("16", "32", "64"))
                for c in ("mlp", "linear", "no-compass")
            )
            + " |"
        )
    print()
    print("| world | mlp (m = 16/32/64) | linear | no-compass |")
    print("|---|---|---|---|")
    print("\n".join(learn))


if __name__ == "__main__":
    main()
