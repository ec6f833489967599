"""The short arms' tables of docs/measurements/sensing.md and placed.md: one row an arm
of each rays store, judged where selection never looked.

Each store holds one experiment of ``experiments/rays/``: one robot (its rangefinders,
their range, its controller class) and two arms on the same seeds, FS and the relay of
perfect information. A row gives the arm's seeds, its held-out mean dEnd (median and
range), the trials robust from >= 80 % of the held-out starts, the two-sided
Mann-Whitney p against the same robot's FS arm, the exact-start median and the median
CPU a trial (:mod:`prefevo.analysis.report.arms`, as scripts/search_rows.py reads them).
Held-out outcomes a store lacks are computed and kept in it.

    python scripts/rays_table.py results/rays/*.db
    python scripts/rays_table.py results/rays/*.db --figure docs/measurements/rays-short-arms.png

``--placed`` gives the table of the worlds that place the barrier anew at each start
(Task.placement_x_m; ``experiments/placed/``), the robot without rays among them (the
control), and leaves the others out, as the default leaves these out.

    python scripts/rays_table.py --placed results/placed/*.db

``--barrier HALF`` gives the table of the stores whose barrier reaches HALF metres either
side of its centre (default 2.7, v2-half27's; 3.6 is v2's longer barrier), so that each
barrier's arms are one table.

    python scripts/rays_table.py --barrier 3.6 results/rays/*.db

``--figure`` also draws the table as the peers' table is drawn
(:func:`prefevo.analysis.report.peers.draw`): a panel a robot, its two arms' trials as
dots at their held-out mean dEnd (a robust trial filled), each arm's median a bar, the
robot's FS median dashed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from prefevo.analysis.report.arms import rows_of, summary
from prefevo.analysis.report.held_out import StoreSaver
from prefevo.analysis.report.peers import draw
from prefevo.cli.argtypes import positive_float
from prefevo.store import Store, StoreError

HEADER = (
    "| rays | range | controller | arm | seeds | held-out mean dEnd: median (range) | robust "
    "| p | exact start | CPU a trial | arm in the stores |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|"
)


def rays_of(robot: dict[str, Any]) -> str:
    """``2 at +-25``, ``4 at +-15, +-45``, ``6 over +-90``: the rays' angles in words."""
    angles = robot.get("rangefinder_angles_deg", [])
    if not angles:
        return "none"
    magnitudes = sorted({abs(a) for a in angles})
    if len(magnitudes) <= 2:
        return f"{len(angles)} at " + ", ".join(f"+-{m:g}" for m in magnitudes)
    return f"{len(angles)} over +-{magnitudes[-1]:g}"


def arm_of(key: str, trial: dict[str, Any]) -> str:
    if key.endswith("/fs"):
        return "FS"
    return f"relay, perfect information, handover at generation {trial.get('stop_at_generation')}"


V2_HALF27_BARRIER = 2.7
"""Metres either side of its centre: the barrier of the worlds the short arms ran in."""


def barrier_half(task: dict[str, Any]) -> float | None:
    """How far the task's first obstacle reaches either side of its centre (None: none)."""
    obstacles = task.get("obstacles") or []
    return float(obstacles[0]["half_size"][0]) if obstacles else None


def table(
    paths: list[Path], placed: bool = False, barrier: float = V2_HALF27_BARRIER
) -> list[tuple[tuple[Any, ...], list[str], dict[str, Any]]]:
    """Each arm's sort key (controller class, rays, range, arm), its row's cells and its
    summary (:func:`prefevo.analysis.report.arms.summary`'s entry): of the robots with
    rays in a world that keeps its barrier in place, or (``placed``) of every robot in a
    world that places it anew at each start; in either, of the worlds whose barrier
    reaches ``barrier`` metres either side of its centre."""
    lines = []
    for path in paths:
        saver = StoreSaver(path)
        with saver, Store(path, readonly=True) as store:
            for name in store.experiments():
                config = store.experiment_config(name)
                robot, trial = config.get("robot", {}), config.get("trial", {})
                places = bool(config.get("task", {}).get("placement_x_m", 0.0))
                if places != placed or not (placed or robot.get("rangefinder_angles_deg")):
                    continue
                if barrier_half(config.get("task", {})) != barrier:
                    continue
                arms = rows_of(store, [name], saver)
                against = f"{name}/fs"
                for key, entry in summary(arms, against if against in arms else None).items():
                    d_ends = [t["held_out_mean_d_end"] for t in entry["trials"]]
                    test = entry.get("against")
                    p = "" if key == against or test is None else f"{test['p']:.2g}"
                    rhythm = bool(robot.get("rangefinder_clock_products"))
                    controller = "a rhythm the rays modulate" if rhythm else "the paper's network"
                    cells = [
                        rays_of(robot),
                        f"{robot['rangefinder_range']:g} m"
                        if robot.get("rangefinder_angles_deg")
                        else "",
                        controller,
                        arm_of(key, trial),
                        str(entry["n"]),
                        f"{entry['held_out_median']:.2f} ({min(d_ends):.2f} - {max(d_ends):.2f})",
                        str(entry["robust"]),
                        p,
                        f"{entry['exact_start_median']:.2f} m",
                        f"{entry['cpu_seconds_median']:.0f} s",
                        f"`{key}`",
                    ]
                    order = (
                        rhythm,
                        len(robot.get("rangefinder_angles_deg", [])),
                        robot.get("rangefinder_range", 0.0),
                        key != against,
                    )
                    lines.append((order, cells, entry))
    return sorted(lines, key=lambda line: line[0])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stores", type=Path, nargs="+", metavar="STORE", help="rays stores")
    parser.add_argument("--figure", type=Path, metavar="PNG", help="also draw the table here")
    parser.add_argument(
        "--placed", action="store_true", help="the worlds that place the barrier at each start"
    )
    parser.add_argument(
        "--barrier", type=positive_float, default=V2_HALF27_BARRIER, metavar="HALF",
        help="the stores whose barrier reaches HALF m either side of its centre (2.7)",
    )  # fmt: skip
    args = parser.parse_args()
    missing = [path for path in args.stores if not path.is_file()]
    for path in missing:
        sys.stderr.write(f"rays_table: error: {path}: no such results store\n")
    if missing:
        return 2
    try:
        rows = table(args.stores, args.placed, args.barrier)
    except StoreError as error:
        sys.stderr.write(f"rays_table: error: {error}\n")
        return 2
    if args.figure is not None:
        draw(
            [
                {**entry, "group": ", ".join(cells[:3]), "method": cells[3].split(",")[0]}
                for _, cells, entry in rows
            ],
            args.figure,
        )
    print(HEADER)
    for _, cells, _ in rows:
        print("| " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
