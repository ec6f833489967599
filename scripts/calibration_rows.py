"""The rows of docs/measurements/premise.md's tables, from `prefevo calibrate --json` files.

Usage: ``python scripts/calibration_rows.py docs/calibration/*.json [--budgets 150,300]``
(the budgets every file has; the premise table shows 150 and 300).
"""

from __future__ import annotations

import json
import sys


def main() -> None:
    args = sys.argv[1:]
    budgets = ["150", "300"]
    if "--budgets" in args:
        at = args.index("--budgets")
        budgets = args[at + 1].split(",")
        del args[at : at + 2]
    header = " | ".join(f"g{b} reached | g{b} median dEnd" for b in budgets)
    print(f"| world | arm | {header} |")
    print("|---|---|" + "---|---|" * len(budgets))
    learn = []
    for path in args:
        with open(path) as f:
            table = json.load(f)
        name = table["world"]["name"]
        # the trial options a calibration ran with (calibrate --combine) end its name
        options = table["experiment"].split(f"-g{max(budgets, key=int)}", 1)[-1].lstrip("-")
        options = options.replace("learned", "").strip("-")
        if options:
            key, _, value = options.partition("-")
            name = f"{name} ({key} {value})"
        for arm, per_budget in table["search"].items():
            cells = " | ".join(
                f"{per_budget[b]['reached']:.0%} of {per_budget[b]['n']} | "
                f"{per_budget[b]['median_d_end']:.2f}"
                for b in budgets
            )
            print(f"| {name} | {arm} | {cells} |")
        model = table["learnability"]
        shown = sorted(model["mlp"], key=int)  # the shown-policy counts m it measured
        learn.append(
            f"| {name} | "
            + " | ".join(
                "/".join(f"{model[c][m]:.2f}" for m in shown)
                for c in ("mlp", "linear", "no-compass")
            )
            + " |"
        )
    print()
    counts = "/".join(shown) if learn else ""
    print(f"| world | mlp (m = {counts}) | linear | no-compass |")
    print("|---|---|---|---|")
    print("\n".join(learn))


if __name__ == "__main__":
    main()
