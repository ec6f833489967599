"""The HTTP API and the page of ``prefevo serve`` (FastAPI), and the guards in front of them.

Nobody but the person at this machine gets in:

* every request needs the session's token: ``?token=`` on the first visit (answered
  with an httponly, samesite=strict cookie and a redirect to a clean URL, as Jupyter
  does), then the cookie, or an ``Authorization: token ...`` header for scripts;
* the token and the CSRF token are derived (HMAC-SHA256) from a random 256-bit secret
  kept in the session file (:func:`session_tokens`): a new session file gets new,
  unguessable ones, and the same file served again keeps them, so that an open tab
  survives a restart of the server;
* a request whose ``Host`` is not this server's (DNS rebinding) or whose ``Origin``
  is another site's is refused (:mod:`prefevo.web.access`: behind an HTTPS proxy,
  ``--public-url`` adds the browsers' host and origin, and the cookies are ``Secure``);
* requests that change state (POST) need the page's CSRF token in ``X-CSRF-Token``;
* bodies are validated by pydantic models that forbid unknown fields; a bad request
  gets a 4xx with a clear message and changes nothing, never a traceback.

Endpoints (JSON): ``GET /api/scene`` (the world and the robot's shape), ``GET
/api/state`` (the live panel), ``GET /api/pair`` (the pair on screen with both
replays), ``GET /api/best`` (the best current robot's replay), ``GET /api/answers``
(every stored answer), ``POST /api/answer`` and ``POST /api/undo``.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import html
import secrets
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict, Field, StringConstraints
from starlette.exceptions import HTTPException as StarletteHTTPException

from prefevo.web import views
from prefevo.web.access import Access, PublicURL, allowed_hosts
from prefevo.web.session import Conflict, InvalidAnswer, Session

STATIC = Path(__file__).parent / "static"
TOKEN_HEADER = "authorization"
CSRF_HEADER = "x-csrf-token"
MAX_BODY = 4096
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
CONTENT_SECURITY_POLICY = (
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
    "connect-src 'self'; object-src 'none'; base-uri 'none'; frame-ancestors 'none'; "
    "form-action 'self'"
)

RequestId = Annotated[
    str,
    StringConstraints(pattern=r"^[A-Za-z0-9_-]{8,64}$"),
    Field(description="Chosen by the client; the same id sent again is stored once."),
]


class AnswerIn(BaseModel):
    """An answer to the pair on screen."""

    model_config = ConfigDict(extra="forbid", strict=True)

    question: Annotated[int, Field(ge=0, lt=2**31)]
    """The pair's question number, from GET /api/pair."""
    choice: Literal["left", "right", "cant_tell"]
    request_id: RequestId
    viewed_ms: Annotated[float, Field(ge=0, allow_inf_nan=False)]
    """How long the page showed the pair before this answer (milliseconds, measured
    by the browser): the stored ``shown_at`` is the time of the answer minus this. It
    may not exceed the time since the server offered the pair."""


class UndoIn(BaseModel):
    """Take back the last answer."""

    model_config = ConfigDict(extra="forbid", strict=True)

    request_id: RequestId


def session_tokens(session: Session) -> tuple[str, str]:
    """The (token, CSRF token) of a session, derived from the secret in its file
    (:func:`secret_tokens`)."""
    return secret_tokens(session.web_secret)


def secret_tokens(web_secret: str) -> tuple[str, str]:
    """The (token, CSRF token) derived from a session's secret (hex).

    Each is an HMAC of the secret with its own label, so that one does not give away
    the other: the CSRF token is written into the page, the token only into the link
    and an httponly cookie.
    """
    key = bytes.fromhex(web_secret)

    def derive(label: bytes) -> str:
        digest = hmac.new(key, b"prefevo serve " + label, hashlib.sha256).digest()
        return base64.urlsafe_b64encode(digest).rstrip(b"=").decode()

    return derive(b"token"), derive(b"csrf token")


def cookie_name(port: int) -> str:
    """Cookies ignore ports: one name per port keeps two servers apart."""
    return f"prefevo-token-{port}"


def set_token_cookie(
    response: Response, name: str, token: str, *, secure: bool, path: str = "/"
) -> None:
    """The cookie a token becomes: httponly, samesite=strict, and ``Secure`` where the
    browsers reach the server by HTTPS (:attr:`prefevo.web.access.Access.secure`)."""
    response.set_cookie(name, token, httponly=True, samesite="strict", path=path, secure=secure)


def _error(status: int, message: str, **extra: Any) -> JSONResponse:
    return JSONResponse({"error": message, **extra}, status_code=status)


def _validation_problems(error: RequestValidationError) -> list[str]:
    lines = []
    for item in error.errors():
        loc = [str(p) for p in item.get("loc", ()) if p != "body"]
        where = ".".join(loc) or "body"
        message = item.get("msg", "invalid")
        if item.get("type") == "extra_forbidden":
            message = "unknown field (check the spelling)"
        lines.append(f"{where}: {message}")
    return lines


def create_app(
    session: Session,
    *,
    token: str,
    csrf_token: str,
    hosts: set[str],
    port: int,
    member: int | None = None,
    public: PublicURL | None = None,
) -> FastAPI:
    """The app for one running session. ``hosts``: accepted ``Host`` values (see
    :func:`allowed_hosts`); ``port`` names the cookie; ``member``: the crowd's person
    whose token this app takes (:mod:`prefevo.web.study.crowd`), who sees their own answers;
    ``public``: the URL the browsers use behind a proxy (:class:`~prefevo.web.access.Access`)."""
    app = FastAPI(
        title="prefevo serve", docs_url=None, redoc_url=None, openapi_url=None, debug=False
    )
    cookie = cookie_name(port)
    access = Access.of(hosts, public)

    def authenticated(request: Request) -> bool:
        given = [request.cookies.get(cookie, "")]
        header = request.headers.get(TOKEN_HEADER, "")
        if header.lower().startswith("token "):
            given.append(header[6:].strip())
        given.append(request.query_params.get("token", ""))
        return any(g and secrets.compare_digest(g.encode(), token.encode()) for g in given)

    @app.middleware("http")
    async def guard(request: Request, call_next: Callable[[Request], Awaitable[Response]]):
        refused = access.refusal(request.headers.get("host", ""), request.headers.get("origin"))
        if refused is not None:
            return _error(403, refused)
        if request.headers.get("sec-fetch-site") == "cross-site":
            return _error(403, "refused: cross-site request")
        if not authenticated(request):
            if request.url.path.startswith("/api/"):
                return _error(401, "token missing or wrong: open the link prefevo serve printed")
            return HTMLResponse(
                "<!doctype html><title>prefevo</title><p>This page needs the link that "
                "<code>prefevo serve</code> printed (it ends in <code>?token=...</code>).",
                status_code=401,
            )
        if request.method not in SAFE_METHODS:
            given = request.headers.get(CSRF_HEADER, "")
            if not (given and secrets.compare_digest(given.encode(), csrf_token.encode())):
                return _error(403, "refused: missing or wrong CSRF token (reload the page)")
            length = request.headers.get("content-length")
            if length is None or not length.isdigit() or int(length) > MAX_BODY:
                return _error(413, f"a request body must be given, at most {MAX_BODY} bytes")
        if request.query_params.get("token") and request.url.path == "/":
            # first visit: trade the token in the URL for a cookie, then a clean URL
            response: Response = RedirectResponse("/", status_code=303)
            set_token_cookie(response, cookie, token, secure=access.secure)
        else:
            response = await call_next(request)
        response.headers["Content-Security-Policy"] = CONTENT_SECURITY_POLICY
        response.headers["X-Content-Type-Options"] = "nosniff"
        response.headers["Referrer-Policy"] = "no-referrer"
        response.headers["X-Frame-Options"] = "DENY"
        if request.url.path.startswith("/api/") or request.url.path == "/":
            response.headers["Cache-Control"] = "no-store"
        return response

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, error: RequestValidationError) -> JSONResponse:
        problems = _validation_problems(error)
        return _error(422, "invalid request: " + "; ".join(problems), problems=problems)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, error: StarletteHTTPException) -> JSONResponse:
        return _error(error.status_code, str(error.detail))

    @app.exception_handler(Conflict)
    async def conflict(request: Request, error: Conflict) -> JSONResponse:
        return _error(409, str(error))

    @app.exception_handler(InvalidAnswer)
    async def invalid_answer(request: Request, error: InvalidAnswer) -> JSONResponse:
        return _error(422, f"invalid request: {error}")

    @app.exception_handler(Exception)
    async def crashed(request: Request, error: Exception) -> JSONResponse:
        return _error(500, "internal error (see the server's log)")

    page = (STATIC / "index.html").read_text(encoding="utf-8")

    @app.get("/", response_class=HTMLResponse)
    def index() -> HTMLResponse:
        return HTMLResponse(page.replace("{{CSRF_TOKEN}}", html.escape(csrf_token)))

    @app.get("/api/scene")
    def get_scene() -> dict[str, Any]:
        return {"variant": session.config.variant, **session.scene}

    @app.get("/api/state")
    def get_state() -> dict[str, Any]:
        return views.state(session, member)

    @app.get("/api/pair")
    def get_pair() -> dict[str, Any]:
        return {"pair": views.pair(session, member)}

    @app.get("/api/best")
    def get_best() -> dict[str, Any]:
        return {"best": views.best(session)}

    @app.get("/api/answers")
    def get_answers() -> dict[str, Any]:
        return {"answers": views.answers(session, member=member)}

    @app.post("/api/answer")
    def post_answer(body: AnswerIn) -> dict[str, Any]:
        # a crowd's member answers as themselves (prefevo.web.study.crowd)
        stored, duplicate = session.answer(
            body.question, body.choice, body.request_id, body.viewed_ms / 1000, member=member
        )
        return {"stored": True, "duplicate": duplicate, "answer": stored.as_dict()}

    @app.post("/api/undo")
    def post_undo(body: UndoIn) -> dict[str, Any]:
        undone, duplicate = session.undo(body.request_id)
        return {"undone": undone.as_dict(), "duplicate": duplicate}

    app.mount("/static", StaticFiles(directory=STATIC), name="static")
    return app


__all__ = [
    "AnswerIn",
    "UndoIn",
    "allowed_hosts",
    "cookie_name",
    "create_app",
    "secret_tokens",
    "session_tokens",
    "set_token_cookie",
]
