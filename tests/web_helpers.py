"""What the web tests share: the fixed token, CSRF token and port the test app runs
with, a small fast session config, and fresh request ids. Import after
``pytest.importorskip("fastapi")``: the app needs the ``web`` extra."""

from __future__ import annotations

import uuid

from prefevo.config import TrialConfig, trial_config
from prefevo.web.app import allowed_hosts, create_app
from prefevo.web.session import Session

PORT = 8765
BASE = f"http://127.0.0.1:{PORT}"
TOKEN = "test-token-0123456789abcdef"
CSRF = "test-csrf-0123456789abcdef"


def web_config(variant: str = "ppl", generations: int = 80, **overrides: object) -> TrialConfig:
    """A round every 2 generations of 10 robots walking T = 100 steps: pairs come fast."""
    raw = dict(
        variant=variant,
        seed=4,
        generations=generations,
        population=10,
        query_interval=2,
        train_after_round=20,
        train_burst=5,
        task={"steps": 100},
    )
    raw.update(overrides)
    return trial_config(raw)


def rid() -> str:
    """A fresh request id, as the page makes one per answer or undo."""
    return uuid.uuid4().hex


def make_app(session: Session):  # noqa: ANN201 (FastAPI's app)
    """The app over ``session`` with the tokens above, served on 127.0.0.1:PORT."""
    return create_app(
        session, token=TOKEN, csrf_token=CSRF, hosts=allowed_hosts("127.0.0.1", PORT), port=PORT
    )
