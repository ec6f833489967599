"""End to end in a real headless Chromium: `prefevo serve`, the page, keys, clicks, a refresh.

Uses Debian's ``chromium`` (``/usr/bin/chromium``, which ``.ci/run`` installs) driven by
Playwright; Playwright's own browser download is never used. Without Chromium or
Playwright the test is skipped with the reason, except in CI (``PREFEVO_CI=1``), where
it fails instead.
"""

from __future__ import annotations

import os
import queue
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path
from urllib.parse import urljoin

import pytest

#: Debian's chromium; PREFEVO_CHROMIUM names another executable.
CHROMIUM = os.environ.get("PREFEVO_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
IN_CI = os.environ.get("PREFEVO_CI") == "1"
SCREENSHOT = os.environ.get("PREFEVO_SCREENSHOT")  # also save the screenshot here


def _missing() -> str | None:
    try:
        import playwright.sync_api  # noqa: F401
    except ModuleNotFoundError:
        return "the browser test needs playwright: pip install -e '.[dev]'"
    if not os.access(CHROMIUM, os.X_OK):
        return f"the browser test needs Debian's chromium at {CHROMIUM}: apt-get install chromium"
    for module in ("fastapi", "uvicorn"):
        try:
            __import__(module)
        except ModuleNotFoundError:
            return f"the browser test needs the web extra ({module}): pip install -e '.[web]'"
    return None


@pytest.fixture(scope="module")
def browser_ready():
    reason = _missing()
    if reason is not None:
        if IN_CI:
            pytest.fail(f"CI must run the browser test, but {reason}")
        # shown in pytest's warnings summary even without -rs
        warnings.warn(f"browser test skipped: {reason}", stacklevel=1)
        pytest.skip(reason)


def start_server(tmp_path: Path) -> tuple[subprocess.Popen, str, Path]:
    task = tmp_path / "task.toml"
    task.write_text("steps = 200\n")
    db = tmp_path / "session.db"
    command = [
        sys.executable,
        "-m",
        "prefevo.cli",
        "serve",
        "--variant",
        "ppl",
        "--task",
        str(task),
        "--db",
        str(db),
        "--port",
        "0",
        "--population",
        "8",
        "--query-interval",
        "2",
    ]
    server = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1
    )
    lines: queue.Queue[str] = queue.Queue()

    def read() -> None:
        assert server.stdout is not None
        for line in server.stdout:
            lines.put(line)

    threading.Thread(target=read, daemon=True).start()
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=1)
        except queue.Empty:
            if server.poll() is not None:
                break
            continue
        found = re.search(r"http://127\.0\.0\.1:\d+/\?token=[A-Za-z0-9_-]+", line)
        if found:
            return server, found.group(0), db
    server.kill()
    _, err = server.communicate(timeout=10)
    raise AssertionError(f"prefevo serve printed no URL; stderr: {err[-2000:]}")


def stop_server(server: subprocess.Popen) -> int:
    server.send_signal(signal.SIGINT)
    try:
        return server.wait(timeout=20)
    except subprocess.TimeoutExpired:
        server.kill()
        return server.wait(timeout=10)


def wait_question(page, question: int) -> None:
    page.wait_for_function(
        "(q) => window.prefevo && window.prefevo.question === q", arg=question, timeout=60_000
    )


def robots_drawn(page) -> list[int]:
    # both 3D views have drawn frames with the robot's blue torso in them
    page.wait_for_function(
        "() => ['left', 'right'].every((side) => window.prefevo.renderedFrames(side) > 2)",
        timeout=30_000,
    )
    return page.evaluate(
        "() => [window.prefevo.robotPixels('left'), window.prefevo.robotPixels('right')]"
    )


def test_a_person_answers_in_a_real_browser(browser_ready, tmp_path):
    from playwright.sync_api import sync_playwright

    server, url, db = start_server(tmp_path)
    errors: list[str] = []
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 860})
            page.on("pageerror", lambda error: errors.append(str(error)))
            page.goto(url)
            assert "token" not in page.url  # traded for a cookie
            wait_question(page, 0)
            left, right = robots_drawn(page)
            assert left > 50 and right > 50, (left, right)
            # pause: software WebGL at 30 frames a second would slow the search
            page.click("#play")
            assert page.text_content("#play") == "Play"
            page.fill("#scrub", "500")  # scrub to T/2; both views follow
            assert page.text_content("#clock") == "2.0 s"  # T/2 of T = 200 steps of 0.02 s
            page.keyboard.press("ArrowLeft")  # "left is better", by keyboard
            wait_question(page, 1)
            page.wait_for_function(
                "() => document.getElementById('stat-preferences').textContent === '1'"
            )
            page.click("#answer-right")  # "right is better", by click
            wait_question(page, 2)
            shown = page.evaluate("() => document.body.dataset.question")
            page.reload()  # a refresh shows the same pending pair
            wait_question(page, 2)
            assert page.evaluate("() => document.body.dataset.question") == shown
            robots_drawn(page)
            page.keyboard.press(" ")  # pause again, by keyboard
            assert page.text_content("#play") == "Play"
            page.keyboard.press("ArrowDown")  # "can't tell"
            wait_question(page, 3)
            page.click("#undo")  # and take it back: question 2 is on screen again
            wait_question(page, 2)
            page.click("#watch-best")
            page.wait_for_selector("#best:not([hidden])")
            page.keyboard.press("Escape")
            page.wait_for_selector("#best", state="hidden")
            shot = tmp_path / "web.png"
            page.screenshot(path=str(shot))
            print(f"screenshot: {shot}")
            if SCREENSHOT:
                page.screenshot(path=SCREENSHOT)
            stored = page.request.get(urljoin(page.url, "/api/answers")).json()["answers"]
            browser.close()
    finally:
        code = stop_server(server)
    assert errors == []
    assert code == 0
    assert shot.stat().st_size > 10_000
    assert [(a["question"], a["choice"]) for a in stored] == [
        (0, "left"),
        (1, "right"),
        (2, "cant_tell"),
    ]
    assert stored[2]["undone_at"] is not None
    assert stored[0]["undone_at"] is None and stored[1]["undone_at"] is None
    conn = sqlite3.connect(db)
    try:
        rows = conn.execute(
            "SELECT question, choice, left_key, right_key FROM answers ORDER BY id"
        ).fetchall()
    finally:
        conn.close()
    assert [(q, c) for q, c, _, _ in rows] == [(0, "left"), (1, "right"), (2, "cant_tell")]
    assert all(left != right for _, _, left, right in rows)
