"""The pages of a study (``prefevo study``), as HTML text, and its participants as CSV.

Every text from outside (the study file's, a platform id) is escaped. Pages carry no
script of their own but the participant's banner (``/study/static/study.js``), so the
Content-Security-Policy of :mod:`prefevo.web.app` holds for them too. A page that
refuses something says why in one line: its ``<p class="message">``.
"""

from __future__ import annotations

import csv
import html
import io
import re
from datetime import UTC, datetime
from typing import Any

from prefevo.web.study.file import StudyConfig

#: The participants' columns, in the CSV and the researcher's table.
COLUMNS = (
    "pseudonym",
    "platform_id",
    "condition",
    "state",
    "timed_out",
    "answers",
    "minutes",
    "generation",
    "generations",
    "trial_id",
    "member",
    "replaces",
    "consented_at",
)
STYLE = '<link rel="stylesheet" href="/study/static/study.css">'


def _paragraphs(text: str) -> str:
    """A study file's text as paragraphs: blank lines part them, a newline breaks a line."""
    parts = [p.strip() for p in re.split(r"\n\s*\n", text.strip()) if p.strip()]
    return "\n".join(f"<p>{html.escape(p).replace(chr(10), '<br>')}</p>" for p in parts)


def document(title: str, body: str, *, refresh: int | None = None) -> str:
    """A whole page: ``body`` is HTML already."""
    again = "" if refresh is None else f'<meta http-equiv="refresh" content="{refresh}">'
    return (
        '<!doctype html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f'<title>{html.escape(title)}</title>\n<link rel="icon" href="data:,">\n{STYLE}\n'
        f'{again}</head>\n<body class="study">\n<main>\n{body}\n</main>\n</body>\n</html>\n'
    )


def message_page(title: str, message: str) -> str:
    """A page that says one thing, in one line (a refusal, a full study)."""
    line = " ".join(message.split())
    return document(
        title, f'<h1>{html.escape(title)}</h1>\n<p class="message">{html.escape(line)}</p>'
    )


def consent_page(study: StudyConfig, arrival: str, platform_id: str | None) -> str:
    """The study link's page: what the participant agrees to, the instructions, and
    the form that agrees (its arrival id makes a form sent twice one participant)."""
    platform = (
        ""
        if platform_id is None
        else f'<input type="hidden" name="platform_id" value="{html.escape(platform_id)}">'
    )
    limit = study.time_limit_minutes
    timing = (
        ""
        if limit is None
        else f'<p class="limit">You have {limit:g} minutes from when you agree.</p>'
    )
    body = f"""<h1>Before you begin</h1>
<section class="consent"><h2>Consent</h2>
{_paragraphs(study.consent)}
</section>
<section class="instructions"><h2>What you will do</h2>
{_paragraphs(study.instructions)}
{timing}
</section>
<form method="post" action="/study/consent">
<input type="hidden" name="arrival" value="{html.escape(arrival)}">
{platform}
<button type="submit" name="agree" value="yes">I agree, begin</button>
</form>
<p class="aside">If you do not agree, close this page: nothing about you is stored.</p>"""
    return document("Before you begin", body)


def welcome_page(pseudonym: str, link: str) -> str:
    """After the consent: the participant's pseudonym and their own link back."""
    body = f"""<h1>Thank you</h1>
<p>Your participant id is <strong class="pseudonym">{html.escape(pseudonym)}</strong>.</p>
<p>This browser brings you back to where you were. From another browser, use your own
link (keep it to yourself):</p>
<p class="link"><code>{html.escape(link)}</code></p>
<p><a class="begin" href="/">Begin</a></p>"""
    return document("Thank you", body)


def done_page(code: str) -> str:
    body = f"""<h1>Done: thank you</h1>
<p>Your part of the study is complete. Your completion code is:</p>
<p class="code"><strong>{html.escape(code)}</strong></p>
<p>Enter it on the platform that sent you here.</p>"""
    return document("Done: thank you", body)


def trial_page(index: str, csrf_token: str) -> str:
    """The page of ``prefevo serve`` for a participant: their CSRF token, and a banner
    (their pseudonym, the time left; it leaves for the completion page when done)."""
    page = index.replace("{{CSRF_TOKEN}}", html.escape(csrf_token))
    banner = (
        '<p id="study-banner" role="status"></p>\n'
        '<script type="module" src="/study/static/study.js"></script>\n'
    )
    page = page.replace("</head>", f"{STYLE}\n</head>", 1)
    return page.replace("</body>", banner + "</body>", 1)


def _cell(value: Any) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return html.escape(str(value))


def admin_page(summary: dict[str, Any]) -> str:
    """The researcher's page: the conditions, and every participant (it reloads itself)."""
    conditions = "\n".join(
        f"<tr><td>{html.escape(c['name'])}</td><td>{c['variant']}</td>"
        f"<td>{c['user_model']}</td><td>{c['world']}</td>"
        f"<td>{c['participants']} of {c['capacity']}</td>"
        f"<td>{_cell(c.get('crowd'))}</td></tr>"
        for c in summary["conditions"]
    )
    head = "".join(f"<th>{name.replace('_', ' ')}</th>" for name in COLUMNS)
    rows = "\n".join(
        "<tr>" + "".join(f"<td>{_cell(_shown(row, name))}</td>" for name in COLUMNS) + "</tr>"
        for row in summary["rows"]
    )
    body = f"""<h1>Study {html.escape(summary["study"])}: the researcher's page</h1>
<p>{summary["participants"]} of {summary["capacity"]} participants.
<a href="/study/admin/status.json">JSON</a> · <a href="/study/admin/export.csv">CSV</a></p>
<h2>Conditions</h2>
<table class="conditions"><tr><th>name</th><th>variant</th><th>user model</th><th>world</th>
<th>participants</th><th>crowd (answers a pair)</th></tr>
{conditions}
</table>
<h2>Participants</h2>
<table class="participants"><tr>{head}</tr>
{rows}
</table>"""
    return document(f"Study {summary['study']}", body, refresh=30)


def _shown(row: dict[str, Any], name: str) -> Any:
    value = row[name]
    if name == "consented_at":
        return iso_time(value)
    return value


def iso_time(seconds: float) -> str:
    return datetime.fromtimestamp(seconds, UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def rows_csv(rows: list[dict[str, Any]]) -> str:
    """The participants as CSV, one row each, :data:`COLUMNS` in order."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in rows:
        writer.writerow(
            [
                "" if row[c] is None else iso_time(row[c]) if c == "consented_at" else row[c]
                for c in COLUMNS
            ]
        )
    return out.getvalue()
