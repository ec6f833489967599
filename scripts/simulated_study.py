"""A study of simulated participants, run through ``prefevo study`` as people take part
in one: the committed study ``results/study/simulated.db`` (docs/study.md, "What a study
produces").

    python scripts/simulated_study.py experiments/studies/simulated.toml \\
        --out results/study/simulated.db --full simulated-full.db --workers 0

Starts ``prefevo study STUDY.toml --db FULL`` (FULL: a fresh full store in a temporary
folder, or ``--full``) on a free port, in a process of its own. Then the participants
of :data:`WATCHERS` arrive one at a time: each opens the study link with a platform id,
agrees, and is assigned by the study's own rule (the researcher's status page says to
which condition); then all of them take part at once over HTTP, a thread and an httpx
client each, doing what a participant's page does: the robots page (its CSRF token),
the scene, ``/api/state`` every 0.2 s, each pair (``/api/pair``) answered
(``/api/answer``), until their trial has run its generations, then the completion page.

A participant answers by what the page shows, never by the search's numbers: the two
replays' torso poses and the scene's light and barrier edge. Each watches one thing
(:class:`Watcher`): where the walk ends (its distance to the light at the last frame),
how near it passes the barrier's edge half-way (at the replay's half frame), or both
averaged: the paper's eq. 7, eq. 6 and eq. 5 as seen. Some slip (take the other robot
with a probability, from a seeded draw of their own) or cannot tell two walks apart
within a margin. A crowd's members each answer every pair.

Then the server is stopped and the study's report is written from the full store
(``prefevo report FULL --out REPORT``; it computes the held-out outcomes into the
store, and reads the agreement with the surrogate's rule from the trials' checkpoints);
the full store is exported as a compact one (``prefevo export --format store``, then
``prefevo compact``: the participants' tags and answers, no secrets, checkpoints or
pickled models) and written to ``--out``. The trials train while a pair waits, so a
second run is another study of the same participants, not the same bits.
"""

from __future__ import annotations

import argparse
import math
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

POLL_SECONDS = 0.2
"""How often a participant's page polls ``/api/state`` while no pair waits for them."""
DEADLINE_SECONDS = 3600.0
"""How long a participant takes part at most before the script gives up on the study."""
PLATFORM_PARAM = "PROLIFIC_PID"


@dataclass(frozen=True)
class Watcher:
    """How one simulated participant judges a pair, from what the page shows.

    ``looks_at``: ``end``, the walk that ends nearer the light (eq. 7 as seen);
    ``edge``, the walk nearer the barrier's edge half-way (eq. 6 as seen, eq. 8's
    preference); ``both``, the lower mean of the two (eq. 5 as seen). ``cant_tell``:
    two walks whose distances differ by less than this many metres look the same.
    ``slip``: the probability of taking the other robot. ``seconds``: how long they
    watch a pair before answering."""

    looks_at: str
    cant_tell: float = 0.0
    slip: float = 0.0
    seconds: float = 1.0

    def describe(self) -> str:
        what = {
            "end": "where the walk ends",
            "edge": "how near it passes the barrier's edge half-way",
            "both": "both, averaged",
        }[self.looks_at]
        extra = []
        if self.cant_tell:
            extra.append(f"can't tell within {self.cant_tell} m")
        if self.slip:
            extra.append(f"takes the other robot {self.slip:.0%} of the time")
        return what + ("" if not extra else f" ({', '.join(extra)})")


WATCHERS: dict[str, tuple[Watcher, ...]] = {
    # condition -> its participants in the order they are assigned to it
    "ppl-mlp": (Watcher("both"), Watcher("end", slip=0.2)),
    "fs-ppl-mlp": (Watcher("edge"), Watcher("end")),
    "crowd-fs-ppl-mlp": (
        Watcher("edge"),
        Watcher("end"),
        Watcher("edge", cant_tell=0.2, slip=0.3),
    ),
}


def seen_distance(looks_at: str, replay: dict[str, Any], scene: dict[str, Any]) -> float:
    """What a watcher judges one replay by, from its torso poses (x, y first of each
    frame's 35 numbers) and the scene's light and edge point, in metres."""
    poses = replay["poses"]
    end = poses[-1][:2]
    half = poses[replay["half_frame"]][:2]
    to_light = math.dist(end, scene["target"][:2])
    to_edge = math.dist(half, scene["edge_point"][:2])
    if looks_at == "end":
        return to_light
    if looks_at == "edge":
        return to_edge
    return (to_light + to_edge) / 2


@dataclass
class Participant:
    """One simulated participant's browser: an httpx client, and what they did."""

    client: httpx.Client
    platform_id: str
    watcher: Watcher | None = None
    condition: str = ""
    seed: int = 0
    answers: int = 0
    error: str | None = None
    csrf: str = ""
    draws: random.Random = field(default_factory=random.Random)

    def agree(self) -> None:
        page = self.client.get(f"/study?{PLATFORM_PARAM}={self.platform_id}")
        check(page, "the study link")
        (arrival,) = re.findall(r'name="arrival" value="([^"]+)"', page.text)
        form = {"arrival": arrival, "agree": "yes", "platform_id": self.platform_id}
        check(self.client.post("/study/consent", data=form, follow_redirects=True), "agree")

    def run(self) -> None:
        try:
            self._take_part(time.monotonic() + DEADLINE_SECONDS)
        except Exception as error:  # reported with every other participant's
            self.error = f"{type(error).__name__}: {error}"

    def _take_part(self, deadline: float) -> None:
        assert self.watcher is not None
        self.draws = random.Random(self.seed)
        trial = self.client.get("/")
        check(trial, "the robots page")
        (self.csrf,) = re.findall(r'name="csrf-token" content="([^"]+)"', trial.text)
        scene = self.client.get("/api/scene")
        check(scene, "the scene")
        world = scene.json()
        while time.monotonic() < deadline:
            state = self.client.get("/api/state")
            check(state, "the state")
            status = state.json()["status"]
            if status == "finished":
                check(self.client.get("/study/done"), "the completion page")
                return
            if status == "error":
                raise RuntimeError(f"the search failed: {state.json()['error']}")
            if status != "answer":
                time.sleep(POLL_SECONDS)
                continue
            pair = self.client.get("/api/pair")
            check(pair, "the pair")
            shown = pair.json()["pair"]
            if shown is None:
                continue  # closed meanwhile
            time.sleep(self.watcher.seconds)
            sent = self.client.post(
                "/api/answer",
                json={
                    "question": int(shown["question"]),
                    "choice": self.choose(shown, world),
                    "request_id": uuid.uuid4().hex,
                    "viewed_ms": int(self.watcher.seconds * 1000),
                },
                headers={"X-CSRF-Token": self.csrf},
            )
            if sent.status_code == 409:  # the pair closed while they watched it
                continue
            check(sent, "the answer")
            self.answers += 1
        raise TimeoutError("the trial did not finish before the deadline")

    def choose(self, pair: dict[str, Any], scene: dict[str, Any]) -> str:
        """``left``, ``right`` or ``cant_tell``, as the watcher sees the two walks."""
        assert self.watcher is not None
        looks_at = self.watcher.looks_at
        left = seen_distance(looks_at, pair["left"]["replay"], scene)
        right = seen_distance(looks_at, pair["right"]["replay"], scene)
        if abs(left - right) < self.watcher.cant_tell or left == right:
            return "cant_tell"
        choice = "left" if left < right else "right"
        if self.draws.random() < self.watcher.slip:
            choice = "right" if choice == "left" else "left"
        return choice


def check(response: httpx.Response, what: str) -> None:
    if response.status_code >= 400:
        raise RuntimeError(f"{what}: HTTP {response.status_code}: {response.text[:200]}")


def start_server(
    study: Path, db: Path, workers: int | None = None
) -> tuple[subprocess.Popen[str], str, str]:
    """``prefevo study`` on a free port (``workers``: its ``--workers``): the process, its
    base URL, the researcher's token."""
    command = [sys.executable, "-m", "prefevo", "study", str(study), "--db", str(db)]
    if workers is not None:
        command += ["--workers", str(workers)]
    server = subprocess.Popen([*command, "--port", "0"], stdout=subprocess.PIPE, text=True)
    assert server.stdout is not None
    base = token = None
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (base is None or token is None):
        line = server.stdout.readline()
        if not line:
            break
        print(line.rstrip(), flush=True)
        if found := re.search(r"(http://[^/\s]+)/study\s*$", line):
            base = found.group(1)
        if found := re.search(r"/study/admin\?token=(\S+)", line):
            token = found.group(1)
    if base is None or token is None:
        server.kill()
        raise SystemExit("simulated_study: prefevo study did not print its links")
    return server, base, token


def stop(server: subprocess.Popen[str]) -> None:
    server.send_signal(signal.SIGINT)
    try:
        server.wait(60)
    except subprocess.TimeoutExpired:
        server.kill()


def prefevo(*arguments: str) -> None:
    """Run a prefevo command, its output shown; SystemExit where it fails."""
    done = subprocess.run([sys.executable, "-m", "prefevo", *arguments])
    if done.returncode != 0:
        raise SystemExit(f"simulated_study: prefevo {' '.join(arguments)} failed")


def take_part(base: str, token: str) -> list[Participant]:
    """Every participant of :data:`WATCHERS`: arrivals one at a time, then all at once."""
    admin = httpx.Client(base_url=base, timeout=60.0)
    check(admin.get(f"/study/admin?token={token}"), "the researcher's page")
    people: list[Participant] = []
    places: dict[str, int] = {}
    for i in range(sum(len(w) for w in WATCHERS.values())):
        person = Participant(httpx.Client(base_url=base, timeout=120.0), f"SIM{i:02d}")
        person.agree()
        status = admin.get("/study/admin/status.json")
        check(status, "the researcher's status")
        (row,) = [r for r in status.json()["rows"] if r["platform_id"] == person.platform_id]
        person.condition = row["condition"]
        place = places.get(person.condition, 0)
        places[person.condition] = place + 1
        person.watcher = WATCHERS[person.condition][place]
        person.seed = i
        print(
            f"  {person.platform_id}: {person.condition}, watches {person.watcher.describe()}",
            flush=True,
        )
        people.append(person)
    admin.close()
    threads = [threading.Thread(target=p.run, name=p.platform_id) for p in people]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    for person in people:
        person.client.close()
    return people


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study", type=Path, metavar="STUDY.toml", help="the study file")
    parser.add_argument("--out", type=Path, required=True, help="the compact store to write")
    parser.add_argument("--report", type=Path, help="also write the full store's report here")
    parser.add_argument("--full", type=Path, help="keep the full store here (must not exist)")
    parser.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="prefevo study's --workers (0: the trials in the server's own process)",
    )
    args = parser.parse_args()
    if args.out.exists():
        parser.error(f"--out {args.out}: exists already; a compact store is written new")
    if args.full is not None and args.full.exists():
        parser.error(f"--full {args.full}: exists already; the study starts from nothing")
    with tempfile.TemporaryDirectory() as folder:
        full = args.full or Path(folder) / "study.db"
        started = time.monotonic()
        server, base, token = start_server(args.study, full, args.workers)
        try:
            people = take_part(base, token)
        finally:
            stop(server)
        minutes = (time.monotonic() - started) / 60
        failed = [p for p in people if p.error]
        for person in people:
            print(f"  {person.platform_id}: {person.answers} answers {person.error or ''}")
        if failed:
            return 1
        print(f"simulated_study: {len(people)} participants took part in {minutes:.1f} minutes")
        prefevo("report", str(full), "--out", str(args.report or Path(folder) / "report"))
        compact = Path(folder) / "compact"
        prefevo("export", str(full), "--format", "store", "--out", str(compact))
        (exported,) = compact.glob("*.db")
        prefevo("compact", str(exported))
        args.out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(exported, args.out)
    print(f"simulated_study: wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
