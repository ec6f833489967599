"""End to end in a real headless Chromium: `prefevo serve`, the page, keys, clicks, a
refresh, a restart; and `prefevo study` with three participants of a crowd, each in a
browser context of its own.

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
from typing import Any
from urllib.parse import urljoin, urlparse

import numpy as np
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


def open_page(playwright: Any, errors: list[str]) -> tuple[Any, Any]:
    """Debian's Chromium with one page, whose JavaScript errors go to ``errors``."""
    browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
    page = browser.new_page(viewport={"width": 1400, "height": 860})
    page.on("pageerror", lambda error: errors.append(str(error)))
    return browser, page


def start_server(
    tmp_path: Path, port: int = 0, task_toml: str = "steps = 200\n"
) -> tuple[subprocess.Popen, str, Path]:
    """``prefevo serve`` on the session file in ``tmp_path`` (run again to resume it);
    port 0 picks a free one."""
    task = tmp_path / "task.toml"
    task.write_text(task_toml)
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
        str(port),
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
    try:  # a clean stop finishes the generation in hand: on a loaded machine, seconds more
        return server.wait(timeout=60)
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
            browser, page = open_page(p, errors)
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
            "SELECT question, choice, left_key, right_key FROM web_answers ORDER BY id"
        ).fetchall()
    finally:
        conn.close()
    assert [(q, c) for q, c, _, _ in rows] == [(0, "left"), (1, "right"), (2, "cant_tell")]
    assert all(left != right for _, _, left, right in rows)


def test_each_walk_is_drawn_beside_the_barrier_it_met(browser_ready, tmp_path):
    """A world that places its barrier anew at each start (Task.placement_x_m): each 3D
    view moves the barrier to where its walk's run met it."""
    from playwright.sync_api import sync_playwright

    placing = (
        "steps = 200\nevaluation_starts = 2\nstart_noise_deg = 2.0\nfresh_starts = true\n"
        "placement_x_m = 1.5\n"
    )
    server, url, _ = start_server(tmp_path, task_toml=placing)
    errors: list[str] = []
    try:
        with sync_playwright() as p:
            browser, page = open_page(p, errors)
            page.goto(url)
            wait_question(page, 0)
            robots_drawn(page)
            pair = page.request.get(urljoin(page.url, "/api/pair")).json()["pair"]
            drawn = {side: page.evaluate(f"() => window.prefevo.wallCentres('{side}')")
                     for side in ("left", "right")}  # fmt: skip
            browser.close()
    finally:
        stop_server(server)
    assert errors == []
    for side in ("left", "right"):
        met = [box["center"] for box in pair[side]["replay"]["obstacles"]]
        assert np.allclose(drawn[side], met), side
        assert met[0][0] != 0.0, side  # moved from where the scene has it, (0, 3)


#: True in the page when none of the three answer buttons can be pressed.
ANSWERS_DISABLED = (
    "() => ['answer-left', 'answer-cant', 'answer-right']"
    ".every((id) => document.getElementById(id).disabled)"
)


def test_the_open_tab_survives_a_server_restart(browser_ready, tmp_path):
    from playwright.sync_api import sync_playwright

    server, url, db = start_server(tmp_path)
    port = urlparse(url).port
    assert port is not None
    errors: list[str] = []
    try:
        with sync_playwright() as p:
            browser, page = open_page(p, errors)

            released: list[float] = []

            def slow_pair(route) -> None:
                # the person sees the first pair 2 s after the server offered it
                time.sleep(2.0)
                released.append(time.time())
                route.continue_()

            page.route("**/api/pair", slow_pair)
            page.goto(url)
            wait_question(page, 0)
            page.unroute("**/api/pair")
            page.click("#play")  # pause: software WebGL at 30 frames a second slows the search
            page.click("#answer-left")
            clicked = time.time()
            wait_question(page, 1)

            stop_server(server)
            # the page notices by itself: no answer can be given, and it says why
            page.wait_for_function(
                f"() => window.prefevo.status === 'offline' && ({ANSWERS_DISABLED})()",
                timeout=10_000,
            )
            status = page.text_content("#status").lower()
            assert "cannot reach the server" in status and "kept" in status, status
            page.keyboard.press("ArrowRight")  # ignored while the server is away
            assert page.evaluate(ANSWERS_DISABLED)

            server, again, _ = start_server(tmp_path, port)
            assert again == url  # the same session file: the same link, the same cookie
            # and the tab comes back without a reload, its CSRF token still good
            page.wait_for_function(
                f"() => window.prefevo.status === 'answer' && window.prefevo.question === 1 "
                f"&& !({ANSWERS_DISABLED})()",
                timeout=60_000,
            )
            page.click("#answer-right")
            wait_question(page, 2)
            page.reload()  # a reload works too
            wait_question(page, 2)
            browser.close()
    finally:
        code = stop_server(server)
    assert errors == []
    assert code == 0
    conn = sqlite3.connect(db)
    try:
        rows = conn.execute(
            "SELECT question, choice, shown_at, answered_at FROM web_answers ORDER BY id"
        ).fetchall()
    finally:
        conn.close()
    assert [(q, c) for q, c, _, _ in rows] == [(0, "left"), (1, "right")]
    # shown_at is when the page showed the pair, not when the server offered it 2 s
    # before: the time it was in view is at most the time from the pair's release to
    # the click, however slow the machine (a shown_at of the offer would add 2 s)
    viewed = rows[0][3] - rows[0][2]
    assert 0 <= viewed <= clicked - released[-1] + 0.5, (viewed, clicked - released[-1])


CROWD_STUDY = """name = "browsers"
seed = 3
consent = "Your answers are stored."
instructions = "Say which robot you like more."
completion_code = "CROWD3DONE"

[trial]
train_after_round = 20
train_burst = 5

[trial.task]
steps = 100

[[conditions]]
name = "crowd"
variant = "ppl"
user_model = "mlp"
world = "v1"
generations = 3
population = 8
query_interval = 2
participants = 3
crowd = 3
"""


def start_study(tmp_path: Path) -> tuple[subprocess.Popen, str, Path]:
    """``prefevo study`` on a study of one crowd condition (three participants share a
    trial; a pair closes with their three answers), on a free port."""
    study = tmp_path / "study.toml"
    study.write_text(CROWD_STUDY, encoding="utf-8")
    db = tmp_path / "study.db"
    command = [sys.executable, "-m", "prefevo.cli", "study", str(study), "--db", str(db)]
    server = subprocess.Popen(
        [*command, "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert server.stdout is not None
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        line = server.stdout.readline()
        if not line:
            break
        found = re.search(r"(http://127\.0\.0\.1:\d+)/study\s*$", line)
        if found:
            return server, found.group(1), db
    server.kill()
    _, err = server.communicate(timeout=10)
    raise AssertionError(f"prefevo study printed no study link; stderr: {err[-2000:]}")


def test_three_participants_of_a_crowd_in_three_browsers(browser_ready, tmp_path):
    """Three browser contexts (three people, their own cookies) arrive at the study
    link, agree and answer one trial together: each pair waits for all three, a page
    that has answered says so, and all three end on the completion code."""
    from playwright.sync_api import sync_playwright

    server, base, db = start_study(tmp_path)
    errors: list[str] = []
    keys = ("ArrowLeft", "ArrowRight", "ArrowDown")
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            pages = []
            for i in range(3):
                page = browser.new_context(viewport={"width": 1200, "height": 800}).new_page()
                page.on("pageerror", lambda error: errors.append(str(error)))
                page.goto(f"{base}/study?PROLIFIC_PID=BROWSER{i}")
                page.click("button[name=agree]")
                page.click("a.begin")  # the welcome page, then the robots
                wait_question(page, 0)
                page.click("#play")  # pause: software WebGL in three pages slows the search
                pages.append(page)
            for question in range(3):
                for i, page in enumerate(pages):
                    wait_question(page, question)
                    page.keyboard.press(keys[i])
                    if i < 2:  # the pair waits for the others, and the page says so
                        page.wait_for_function(
                            f"() => window.prefevo.status === 'waiting' && ({ANSWERS_DISABLED})()",
                            timeout=30_000,
                        )
                        assert "waiting for the others" in page.text_content("#status")
            for page in pages:  # the crowd's trial is done: the banner leaves for the code
                page.wait_for_url("**/study/done", timeout=60_000)
                assert "CROWD3DONE" in page.text_content("body")
            browser.close()
    finally:
        code = stop_server(server)
    assert errors == []
    assert code == 0
    conn = sqlite3.connect(db)
    try:
        rows = conn.execute(
            "SELECT question, member, choice FROM web_answers ORDER BY id"
        ).fetchall()
        trials = conn.execute("SELECT COUNT(*) FROM trials WHERE status = 'done'").fetchone()
    finally:
        conn.close()
    choices = ("left", "right", "cant_tell")
    assert rows == [(q, m, choices[m]) for q in range(3) for m in range(3)]
    assert trials == (1,)
