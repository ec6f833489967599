"""Compare two calibration tables (``prefevo calibrate --json``) arm by arm.

For each arm both tables have (FS, FS-PPL with the oracle, ...), at the last budget:
the trials that reached the light (plain and robust count), the median final dEnd,
and the two-sided Mann-Whitney p of the final dEnd of one table's trials against the
other's. Made for the same calibration run under two engines (docs/upgrading.md):
a finding that holds under one engine's bits only is not a finding.

    python scripts/compare_calibrations.py A.json B.json --labels "4.0.1" "4.1.0"
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy.stats import mannwhitneyu


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("first", type=Path)
    parser.add_argument("second", type=Path)
    parser.add_argument("--labels", nargs=2, default=("first", "second"))
    args = parser.parse_args()
    tables = []
    for path in (args.first, args.second):
        try:
            tables.append(json.loads(path.read_text()))
        except (OSError, json.JSONDecodeError) as error:
            sys.stderr.write(f"compare_calibrations: error: {path}: {error}\n")
            return 2
    budget = str(max(int(b) for b in tables[0]["search"][next(iter(tables[0]["search"]))]))
    first, second = args.labels
    print(f"budget g{budget}; reached: dEnd < 1 m (robustly: 80% of 20 starts at 0.5 deg)")
    print(f"{'arm':20s} {first:>22s} {second:>22s}  Mann-Whitney p")
    for arm in tables[0]["search"]:
        if arm not in tables[1]["search"]:
            continue
        cells = [table["search"][arm][budget] for table in tables]
        if any("final_d_end" not in cell for cell in cells):
            sys.stderr.write(
                "compare_calibrations: error: a table lacks each trial's final dEnd; "
                "measure it again with this prefevo (prefevo calibrate on its store)\n"
            )
            return 2
        finals = [np.array(cell["final_d_end"]) for cell in cells]
        p = mannwhitneyu(finals[0], finals[1], alternative="two-sided").pvalue
        shown = []
        for cell, final in zip(cells, finals, strict=True):
            robust = cell.get("reached_robustly")
            robust_text = "" if robust is None else f", {round(robust * final.size)} robustly"
            reached = round(cell["reached"] * final.size)
            shown.append(f"{reached}/{final.size}{robust_text}, {np.median(final):.2f} m")
        print(f"{arm:20s} {shown[0]:>22s} {shown[1]:>22s}  {p:.3g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
