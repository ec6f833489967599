"""Scripted participants for measuring a study's server under load (``prefevo study``).

:class:`ScriptedParticipant` does over HTTP what a participant's page does: it opens
the study link, agrees, loads the robots page (its CSRF token), then polls
``/api/state`` as the page does (every 0.2 s while the search evolves) and the
banner's ``/study/me.json``, fetches each pair and answers it at once, until the
trial has run its generations; then it fetches its completion page. Every request is
timed. It takes any ``httpx.Client`` (a ``fastapi.testclient.TestClient`` is one):
against the app in this process, or against a server elsewhere.

:func:`run_participants` runs many of them at once, one thread each, and
:func:`percentile` summarises their times. Used by tests/test_web_load.py and
benchmarks/bench_study_load.py.
"""

from __future__ import annotations

import re
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import httpx

POLL_SECONDS = 0.2
"""How often the page polls ``/api/state`` while no pair is waiting for it."""
CHOICES = ("left", "right", "cant_tell")


@dataclass(frozen=True)
class Timed:
    """One request: what was asked, its status, how long its answer took."""

    method: str
    path: str
    status: int
    seconds: float


@dataclass
class ScriptedParticipant:
    """One participant's page, scripted; see the module docstring."""

    client: httpx.Client
    platform_id: str
    platform_param: str = "PROLIFIC_PID"
    poll_seconds: float = POLL_SECONDS
    timings: list[Timed] = field(default_factory=list)
    answers: list[dict[str, Any]] = field(default_factory=list)
    """The answers the server stored (its replies), in the order given."""
    error: str | None = None
    csrf: str = ""

    def request(self, method: str, path: str, **options: Any) -> httpx.Response:
        start = time.perf_counter()
        response = self.client.request(method, path, **options)
        self.timings.append(
            Timed(method, path.split("?")[0], response.status_code, time.perf_counter() - start)
        )
        return response

    def run(self, deadline_seconds: float = 300.0) -> None:
        """Take part to the end (or until the deadline); :attr:`error` says what failed."""
        try:
            self._take_part(time.monotonic() + deadline_seconds)
        except Exception as error:  # the load test reports it, with every other
            self.error = f"{type(error).__name__}: {error}"

    def _take_part(self, deadline: float) -> None:
        page = self.request("GET", f"/study?{self.platform_param}={self.platform_id}")
        (arrival,) = re.findall(r'name="arrival" value="([^"]+)"', page.text)
        form = {"arrival": arrival, "agree": "yes", "platform_id": self.platform_id}
        agreed = self.request("POST", "/study/consent", data=form, follow_redirects=True)
        _check(agreed, "agree")
        trial = self.request("GET", "/")
        _check(trial, "open the page")
        (self.csrf,) = re.findall(r'name="csrf-token" content="([^"]+)"', trial.text)
        _check(self.request("GET", "/api/scene"), "the scene")
        polls = 0
        while time.monotonic() < deadline:
            state = self.request("GET", "/api/state")
            _check(state, "the state")
            status = state.json()["status"]
            polls += 1
            if polls % 10 == 0:  # the banner polls its own state too
                _check(self.request("GET", "/study/me.json"), "the banner")
            if status == "finished":
                _check(self.request("GET", "/study/done"), "the completion page")
                return
            if status == "error":
                raise RuntimeError(f"the search failed: {state.json()['error']}")
            if status != "answer":
                time.sleep(self.poll_seconds)
                continue
            pair = self.request("GET", "/api/pair")
            _check(pair, "the pair")
            shown = pair.json()["pair"]
            if shown is None:
                continue  # answered elsewhere, or it closed meanwhile
            question = int(shown["question"])
            body = {
                "question": question,
                "choice": CHOICES[question % 3],
                "request_id": uuid.uuid4().hex,
                "viewed_ms": 0,
            }
            sent = self.request(
                "POST", "/api/answer", json=body, headers={"X-CSRF-Token": self.csrf}
            )
            _check(sent, f"answer question {question}")
            self.answers.append(sent.json()["answer"])
        raise TimeoutError("the trial did not finish before the deadline")


def _check(response: httpx.Response, what: str) -> None:
    if response.status_code >= 400:
        raise RuntimeError(f"{what}: HTTP {response.status_code}: {response.text[:200]}")


def run_participants(
    clients: Sequence[httpx.Client],
    deadline_seconds: float = 300.0,
    platform_ids: Callable[[int], str] = lambda i: f"LOAD{i:03d}",
) -> list[ScriptedParticipant]:
    """One scripted participant per client, all at once (a thread each), to the end."""
    people = [ScriptedParticipant(client, platform_ids(i)) for i, client in enumerate(clients)]
    threads = [
        threading.Thread(target=p.run, args=(deadline_seconds,), name=f"participant-{i}")
        for i, p in enumerate(people)
    ]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return people


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (0-100) of ``values``, by the nearest rank."""
    ordered = sorted(values)
    if not ordered:
        raise ValueError("no values")
    rank = max(1, -(-len(ordered) * q // 100))  # the ceiling of n * q / 100
    return ordered[int(rank) - 1]


def summary(people: Sequence[ScriptedParticipant]) -> dict[str, Any]:
    """Requests, failures, and the p50, p95 and slowest response (seconds) overall and
    per endpoint."""
    timings = [t for p in people for t in p.timings]
    out: dict[str, Any] = {
        "participants": len(people),
        "requests": len(timings),
        "failed": sum(t.status >= 400 for t in timings),
        "answers": sum(len(p.answers) for p in people),
    }
    endpoints: dict[str, list[float]] = {}
    for t in timings:
        endpoints.setdefault(f"{t.method} {t.path}", []).append(t.seconds)
    for name, values in [("all", [t.seconds for t in timings]), *sorted(endpoints.items())]:
        out[name] = {
            "n": len(values),
            "p50": percentile(values, 50),
            "p95": percentile(values, 95),
            "max": max(values),
        }
    return out


__all__ = ["ScriptedParticipant", "Timed", "percentile", "run_participants", "summary"]
