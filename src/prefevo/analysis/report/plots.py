"""Fig. 3-style figures: mean best distance to the target per generation.

One figure per user-model condition (Fig. 3a mlp, 3b linear, 3c no-compass), each
with FS, PPL and FS-PPL. Thick lines are the mean over finished trials of the best
dEnd (eq. 7) in the population; pairs of thin lines bracket +/- one standard error
of the mean, as in the paper's caption. Line styles follow that caption: FS
dashed, PPL solid, FS-PPL dotted (the paper's text says otherwise for FS and PPL;
the legend says which is which). FS uses no user model, so the same FS trials
appear in every condition's figure.

Where the experiment ran the oracle user model (the surrogate's own rule, the
upper bound of what learning can give), every condition's figure also shows PPL
(oracle) and FS-PPL (oracle), dash-dotted in their variant's colour: the same
oracle trials in each figure, as for FS.

matplotlib (extra ``plot``) is imported when a figure is drawn, on the Agg
backend, through :class:`matplotlib.figure.Figure` rather than pyplot, so drawing
keeps no global state.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from prefevo.analysis.report.experiment_cells import CONDITION_TITLES, ExperimentData, held_out_view
from prefevo.analysis.report.experiment_data import load
from prefevo.analysis.report.stats import curve_band
from prefevo.extras import optional_import

if TYPE_CHECKING:
    from prefevo.store import Store

#: Fig. 3's caption: FS dashed, PPL solid, FS-PPL dotted; colours help on screen.
STYLES: dict[str, dict[str, str]] = {
    "fs": {"linestyle": "--", "color": "#1f77b4", "style": "dashed"},
    "ppl": {"linestyle": "-", "color": "#d62728", "style": "solid"},
    "fs-ppl": {"linestyle": ":", "color": "#2ca02c", "style": "dotted"},
}
#: The oracle's curves: dash-dotted (none of the caption's three), in the variant's colour.
ORACLE_STYLE = {"linestyle": "-.", "style": "dash-dot"}
_OTHER_STYLE = {"linestyle": "-.", "color": "black", "style": "dash-dot"}


def line_style(variant: str, oracle: bool = False) -> dict[str, str]:
    """Line style, colour and the style's name in the legend, of a variant's curve."""
    style = STYLES.get(variant, _OTHER_STYLE)
    return {**style, **ORACLE_STYLE} if oracle else dict(style)


FIGSIZE = (6.4, 4.0)
"""Inches; at DPI the PNG is 960 x 600 pixels, the PDF page 460.8 x 288 points."""
DPI = 150
FORMATS = ("png", "pdf")


@dataclass(frozen=True)
class FigureFiles:
    """One condition's figure as written."""

    condition: str | None
    paths: dict[str, Path]
    """Format ("png", "pdf") to file."""
    counts: dict[str, int]
    """Variant label to the number of finished trials in its curve."""
    unfinished: int
    """Trials of the figure's variants that are not done and so not shown."""


def _matplotlib_figure() -> Any:
    matplotlib = optional_import("matplotlib", "plot", "drawing figures")
    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    return Figure


def condition_figure(data: ExperimentData, condition: str | None) -> tuple[Any, FigureFiles]:
    """Draw one condition's Fig. 3 panel, and beside it, where the held-out outcome is
    loaded, the same trials judged from the held-out starts (:func:`held_out_panel`);
    returns the matplotlib Figure and its counts."""
    figure_class = _matplotlib_figure()
    beside = held_out_view(data, condition) is not None
    size = (FIGSIZE[0] * 2, FIGSIZE[1]) if beside else FIGSIZE
    figure = figure_class(figsize=size, dpi=DPI, layout="constrained")
    axes = figure.add_subplot(1, 2, 1) if beside else figure.add_subplot()
    counts: dict[str, int] = {}
    unfinished = 0
    for cell in data.cells_of(condition):
        unfinished += len(cell.rows) - len(cell.done)
        band = curve_band(cell.curves)
        counts[cell.label] = band.n
        if band.n == 0:
            continue
        style = line_style(cell.variant, cell.oracle)
        common = {"linestyle": style["linestyle"], "color": style["color"]}
        held = f", {band.held} ended early" if band.held else ""
        label = f"{cell.label}, {style['style']} (n = {band.n}{held})"
        if band.generations.size == 1:  # a one-generation curve is a point
            common["marker"] = "o"
        axes.plot(band.generations, band.mean, linewidth=2.0, label=label, **common)
        if band.n > 1:
            for sign in (-1.0, 1.0):
                axes.plot(
                    band.generations,
                    band.mean + sign * band.sem,
                    linewidth=0.7,
                    alpha=0.9,
                    **common,
                )
    axes.plot([], [], color="0.4", linewidth=0.7, label="thin lines: mean \u00b1 1 s.e.m.")
    from matplotlib.ticker import MaxNLocator

    axes.xaxis.set_major_locator(MaxNLocator(integer=True))
    axes.set_xlabel("generation")
    axes.set_ylabel("best distance to target, dEnd (eq. 7)")
    axes.set_title(
        f"{data.name}: {CONDITION_TITLES.get(condition, str(condition))}", fontsize="medium"
    )
    axes.legend(fontsize="small", frameon=False)
    axes.grid(True, linewidth=0.3, alpha=0.5)
    if beside:
        axes.set_title(
            f"{data.name}, {condition or 'fs'}: from the exact start (what selection saw)",
            fontsize="medium",
        )
        held_out_panel(figure.add_subplot(1, 2, 2, sharey=axes), data, condition)
    if unfinished:
        figure.text(
            0.01,
            0.005,
            f"finished trials only; {unfinished} pending, running or failed not shown",
            fontsize="x-small",
            color="0.35",
        )
    files = FigureFiles(condition, {}, counts, unfinished)
    return figure, files


def held_out_panel(axes: Any, data: ExperimentData, condition: str | None) -> None:
    """The trials' best robots from the held-out starts. Where the held-out curve was
    loaded (a full store's snapshots, ``every`` generations), its mean +/- 1 s.e.m.
    per variant; else each trial's final outcome (filled) beside its exact-start
    final dEnd (hollow), per variant, with the medians as bars."""
    import numpy as np

    cells = [cell for cell in data.cells_of(condition) if cell.held_out_known.size]
    curves = held_out_view(data, condition) == "curve"
    for index, cell in enumerate(cells):
        style = line_style(cell.variant, cell.oracle)
        common = {"color": style["color"]}
        if curves:
            series = [
                np.array([[h.generation, h.mean_d_end] for h in curve])
                for curve in cell.held_out_curves
                if curve
            ]
            band = curve_band([c[:, 1] for c in series])
            generations = series[int(np.argmax([len(c) for c in series]))][: band.mean.size, 0]
            axes.plot(
                generations,
                band.mean,
                linewidth=2.0,
                linestyle=style["linestyle"],
                label=f"{cell.label} (n = {band.n})",
                **common,
            )
            if band.n > 1:
                for sign in (-1.0, 1.0):
                    axes.plot(
                        generations,
                        band.mean + sign * band.sem,
                        linewidth=0.7,
                        linestyle=style["linestyle"],
                        **common,
                    )
            continue
        known = np.isfinite(cell.held_out) if cell.held_out is not None else []
        held = cell.held_out_known
        exact = cell.finals[known]
        jitter = np.linspace(-0.15, 0.15, held.size) if held.size > 1 else np.zeros(1)
        axes.scatter(index + jitter, held, s=14, label=f"{cell.label} (n = {held.size})", **common)
        axes.scatter(index + jitter, exact, s=14, facecolors="none", edgecolors=style["color"])
        axes.hlines(np.median(held), index - 0.3, index + 0.3, linewidth=2.0, **common)
    if curves:
        axes.set_xlabel("generation")
        axes.set_title("the generations' best robots from 20 held-out starts", fontsize="medium")
    else:
        axes.set_xticks(range(len(cells)), [cell.label for cell in cells], fontsize="small")
        axes.scatter([], [], s=14, facecolors="none", edgecolors="0.4", label="exact start")
        axes.set_title(
            "final best robot: mean dEnd from 20 held-out starts (filled)", fontsize="medium"
        )
    axes.set_ylabel("held-out mean dEnd (m)")
    axes.legend(fontsize="small", frameon=False)
    axes.grid(True, linewidth=0.3, alpha=0.5)


def figure_stem(experiment: str, condition: str | None) -> str:
    return f"fig3-{experiment}-{condition or 'fs'}"


def save_figures(
    store_or_data: Store | ExperimentData,
    out_dir: str | Path,
    experiment: str | None = None,
    formats: tuple[str, ...] = FORMATS,
) -> list[FigureFiles]:
    """Write one Fig. 3-style figure per condition as PNG and PDF under ``out_dir``.

    Raises StoreError if the experiment is absent or has no finished trial.
    """
    data = (
        store_or_data
        if isinstance(store_or_data, ExperimentData)
        else load(store_or_data, experiment)
    )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for condition in data.conditions:
        figure, files = condition_figure(data, condition)
        for fmt in formats:
            path = out / f"{figure_stem(data.name, condition)}.{fmt}"
            # No creation date in the PDF: the same data give the same file.
            metadata = {"CreationDate": None} if fmt == "pdf" else None
            figure.savefig(path, format=fmt, metadata=metadata)
            files.paths[fmt] = path
        written.append(files)
    return written
