"""Each trial's best dEnd per generation in a `prefevo calibrate` database, one panel per arm.

Usage: ``python scripts/calibration_curves.py calibration.db NAME [NAME ...] OUT.png``
(NAME: the calibration's experiments, e.g. ``calibrate-v1-s2026-g2000``; with
``--learned`` or ``--bound`` its arms' experiments, ``NAME-learned``, follow it).
"""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from prefevo.store import Store  # noqa: E402

REACHED = 1.0  # m: the calibration's "reached the light"


def main() -> None:
    if len(sys.argv) < 4:
        raise SystemExit(__doc__.split("\n\n")[1])
    database, names, out = sys.argv[1], sys.argv[2:-1], sys.argv[-1]
    with Store(database, readonly=True) as store:
        arms: dict[str, list[np.ndarray]] = {}
        for row in (row for name in names for row in store.trials(name)):
            arm = row.variant if row.user_model is None else f"{row.variant} ({row.user_model})"
            curve = np.array([r["best_d_end"] for r in store.generations(row.id)])
            arms.setdefault(arm, []).append(curve)
    figure, axes = plt.subplots(1, len(arms), figsize=(5 * len(arms), 3.6), sharey=True)
    for axis, (arm, curves) in zip(np.atleast_1d(axes), sorted(arms.items()), strict=True):
        for curve in curves:
            axis.plot(curve, lw=0.8, alpha=0.7)
        finals = [c[-1] for c in curves]
        reached = sum(f < REACHED for f in finals)
        axis.axhline(REACHED, color="k", ls=":", lw=0.8)
        axis.set_title(f"{arm}: {reached} of {len(curves)} within {REACHED:g} m at the end")
        axis.set_xlabel("generation")
    np.atleast_1d(axes)[0].set_ylabel("best dEnd in the population (m)")
    figure.suptitle(names[0])
    figure.tight_layout()
    figure.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
