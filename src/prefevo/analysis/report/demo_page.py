"""The demo's one page: the committed results first, then this machine's live run.

``prefevo demo`` shows different things and must not confuse them. The committed
results are the project's: the paper's study (the Fig. 3 grid in ``results/``, 20
trials per cell), which method to use (the peers' held-out table,
:mod:`prefevo.analysis.report.peers`) and what a study with people produces (a study of
simulated participants, with its report). The live run (the demo preset, four trials
per cell) shows the machinery at work: progress, a resumable store, a report. Four
replicates cannot show an effect, so the live run's tables count what each trial
reached and leave out the tests (:func:`prefevo.analysis.report.write.render_report`,
``compare_variants``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from prefevo.analysis.report.as_json import report_numbers
from prefevo.analysis.report.document import Document
from prefevo.analysis.report.experiment_cells import VARIANT_LABELS, ExperimentData
from prefevo.analysis.report.write import RenderedReport, write_document
from prefevo.vocabulary import ORACLE

STUDY_ORDER = ("fs", "ppl", "fs-ppl", "ppl-oracle", "fs-ppl-oracle")


def _label(key: str) -> str:
    """A cell key's label, as the report's tables write it ("FS-PPL (oracle)")."""
    variant, oracle = key.removesuffix(f"-{ORACLE}"), key.endswith(f"-{ORACLE}")
    return VARIANT_LABELS[variant] + (f" ({ORACLE})" if oracle else "")


@dataclass(frozen=True)
class DemoPart:
    """One part of the page: its heading, what it is, and its content."""

    heading: str
    introduction: str
    document: Document
    data: ExperimentData | None = None
    """An experiment report's data, for the terminal's summary (None: another part)."""

    @classmethod
    def of_report(cls, heading: str, introduction: str, report: RenderedReport) -> DemoPart:
        """A part that is an experiment's rendered report."""
        return cls(heading, introduction, report.document, report.data)


def reached_line(data: ExperimentData) -> str:
    """ "FS 5/20 (0 robustly, held-out median 4.09 m), ..." for the report's first
    condition: each cell's trials that reached the light from the exact start, those
    that reached it robustly, and the median held-out outcome."""
    numbers = report_numbers(data)
    if not numbers["conditions"]:
        return "no finished trial"
    variants = numbers["conditions"][0]["variants"]
    cells = []
    for key in STUDY_ORDER:
        cell = variants.get(key)
        if cell is None or not cell["n"]:
            continue
        reached = round(cell["reached"] * cell["n"])
        robust = cell["reached_robustly"]
        held = cell.get("held_out_median")
        robustly = (
            ""
            if robust is None
            else f" ({round(robust * cell['n'])} robustly"
            + ("" if held is None else f", held-out median {held:.2f} m")
            + ")"
        )
        cells.append(f"{_label(key)} {reached}/{cell['n']}{robustly}")
    return ", ".join(cells)


def premise_test(data: ExperimentData) -> str | None:
    """The p-value of FS-PPL (oracle) against FS in the first condition, on the trials'
    outcome (held-out where computed), as text."""
    numbers = report_numbers(data)
    for condition in numbers["conditions"][:1]:
        for test in condition["tests"]:
            if (test["a"], test["b"]) == ("fs-ppl-oracle", "fs") and test["p"] is not None:
                nearer = "FS-PPL (oracle)" if test["delta"] < 0 else "FS"
                return (
                    f"FS-PPL (oracle) vs FS on {condition['outcome']} outcomes: "
                    f"Mann-Whitney p = {test['p']:.2g}, {nearer} nearer the light"
                )
    return None


NUMBERS = ("One", "Two", "Three", "Four", "Five", "Six")


def write_demo_page(
    parts: list[DemoPart], out_dir: Path, missing: list[str] | None = None
) -> tuple[Path, Path]:
    """``report.md`` and ``report.html`` in ``out_dir``, holding every part in order;
    ``missing``: a line for each committed part that could not be shown, and why."""
    page = Document("prefevo demo: the committed results and a live run")
    count = NUMBERS[len(parts) - 1] if len(parts) <= len(NUMBERS) else str(len(parts))
    page.paragraph(
        f"{count} part{'s' if len(parts) != 1 else ''}, not to be confused. "
        + " ".join(
            f"Part {i}, {part.heading}: {part.introduction}"
            for i, part in enumerate(parts, start=1)
        )
    )
    if missing:
        page.bullets(missing)
    for i, part in enumerate(parts, start=1):
        title = part.heading[:1].upper() + part.heading[1:]
        page.include(part.document, f"Part {i}. {title}")
    return write_document(page, out_dir)


def summary_lines(part: DemoPart, extra: str) -> list[str]:
    """Two lines for the terminal: what an experiment's part counted, and what it means."""
    data = part.data
    if data is None:
        return [part.heading, extra]
    done = data.counts()["done"]
    return [f"{part.heading} ({done} trials): reached the light {reached_line(data)}", extra]
