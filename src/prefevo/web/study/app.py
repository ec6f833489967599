"""The HTTP side of a study (``prefevo study``): one server, one link, many participants.

:func:`create_study_app` answers every request. Paths under ``/study`` and the page
``/`` are the study's own (:func:`study_pages`); every other path (``/api/...``,
``/static/...``) belongs to a participant's trial and goes, by the token it carries,
to that participant's own app (:func:`prefevo.web.app.create_app`, the app of
``prefevo serve``, with all its guards: the token, Host, Origin, CSRF, bodies). A
token opens its participant's trial and nothing else: there is no path that names a
participant.

* ``GET /study`` (the study link, ``?PROLIFIC_PID=...`` optional): the consent and
  instructions; a returning participant (their cookie, or the platform id they came
  with) goes back to their trial. ``POST /study/consent``: the participant is
  assigned, stored, given a cookie, and sent to ``/study/welcome`` (their pseudonym
  and their own link), then ``/`` (the page of ``prefevo serve``, with a banner).
* ``GET /study/me.json``: the participant's own state (the banner polls it);
  ``GET /study/done``: the completion code, or the redirect to the completion URL,
  once their trial has run its generations.
* ``GET /study/admin`` (``?token=`` the researcher's, once), ``/study/admin/status.json``,
  ``/study/admin/export.csv``: every participant, for the researcher's token only.

Refusals are a 4xx with one line: JSON (``{"error": ...}``) under ``/api/`` and for
``.json`` and ``.csv``, a page otherwise; nothing is written by a refused request.
"""

from __future__ import annotations

import re
import secrets
from collections.abc import Awaitable, Callable
from typing import Annotated, Literal
from urllib.parse import parse_qs

from fastapi import FastAPI, Request
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import Receive, Scope, Send

from prefevo.web.app import (
    CONTENT_SECURITY_POLICY,
    MAX_BODY,
    SAFE_METHODS,
    STATIC,
    TOKEN_HEADER,
    cookie_name,
    set_token_cookie,
)
from prefevo.web.study.pages import (
    admin_page,
    consent_page,
    done_page,
    message_page,
    rows_csv,
    trial_page,
    welcome_page,
)
from prefevo.web.study.server import ParticipantState, StudyServer
from prefevo.web.study.store import Participant

STUDY_STATIC = STATIC / "study"  # web/static/study: the package data stays in one place
PLATFORM_ID = r"^[A-Za-z0-9_.:@-]{1,128}$"
ARRIVAL_ID = r"^[A-Za-z0-9_-]{16,64}$"


def admin_cookie_name(port: int) -> str:
    return f"prefevo-study-admin-{port}"


class ConsentIn(BaseModel):
    """The consent form, as the page sends it."""

    model_config = ConfigDict(extra="forbid", strict=True)

    agree: Literal["yes"]
    arrival: Annotated[str, Field(pattern=ARRIVAL_ID)]
    platform_id: Annotated[str, Field(pattern=PLATFORM_ID)] | None = None


def _wants_json(path: str) -> bool:
    return path.startswith("/api/") or path.endswith((".json", ".csv"))


def refusal(path: str, status: int, message: str, title: str = "Not allowed") -> Response:
    """A one-line refusal, as JSON or as a page (see the module docstring)."""
    if _wants_json(path):
        return JSONResponse({"error": message}, status_code=status)
    return HTMLResponse(message_page(title, message), status_code=status)


def given_tokens(request: Request, cookie: str) -> list[str]:
    """The tokens a request carries: its ``Authorization: token`` header, its
    ``?token=`` and its cookie ``cookie``, in that order."""
    found = []
    header = request.headers.get(TOKEN_HEADER, "")
    if header.lower().startswith("token "):
        found.append(header[6:].strip())
    found.append(request.query_params.get("token", ""))
    found.append(request.cookies.get(cookie, ""))
    return [token for token in found if token]


def create_study_app(server: StudyServer) -> Callable[[Scope, Receive, Send], Awaitable[None]]:
    """The ASGI app of a study: its pages, and each participant's trial by token."""
    pages = study_pages(server)
    cookie = cookie_name(server.port)

    async def app(scope: Scope, receive: Receive, send: Send) -> None:
        path = scope.get("path", "")
        if scope["type"] != "http" or path == "/" or path.startswith("/study"):
            await pages(scope, receive, send)
            return
        request = Request(scope)
        participant = _participant(server, request, cookie)
        trial_app = None
        if participant is not None:
            trial_app = await run_in_threadpool(server.acquire, participant, request.method)
        if participant is None or trial_app is None:
            await pages(scope, receive, send)  # its catch-all says why not
            return
        try:
            await trial_app(scope, receive, send)
        finally:
            server.release(participant)

    return app


def _participant(server: StudyServer, request: Request, cookie: str) -> Participant | None:
    for token in given_tokens(request, cookie):
        found = server.by_token(token)
        if found is not None:
            return found
    return None


def study_pages(server: StudyServer) -> FastAPI:
    """The study's own paths (see the module docstring), and the refusals of the rest."""
    pages = FastAPI(title="prefevo study", docs_url=None, redoc_url=None, openapi_url=None)
    study = server.study
    cookie, admin_cookie = cookie_name(server.port), admin_cookie_name(server.port)
    access = server.access
    index = (STATIC / "index.html").read_text(encoding="utf-8")
    time_up = "Your time for this study is up. Your answers are kept; you can close this page."

    @pages.middleware("http")
    async def guard(request: Request, call_next: Callable[[Request], Awaitable[Response]]):
        path = request.url.path
        refused = access.refusal(request.headers.get("host", ""), request.headers.get("origin"))
        if refused is not None:
            response = refusal(path, 403, refused)
        elif request.headers.get("sec-fetch-site") == "cross-site" and not (
            # the study link is where a recruiting platform sends its participants
            path == "/study" and request.method == "GET"
        ):
            response = refusal(path, 403, "refused: cross-site request")
        elif request.method not in SAFE_METHODS and not _body_fits(request):
            response = refusal(path, 413, f"a request body must be given, at most {MAX_BODY} bytes")
        else:
            response = await call_next(request)
        response.headers["Content-Security-Policy"] = CONTENT_SECURITY_POLICY
        response.headers["X-Content-Type-Options"] = "nosniff"
        # not no-referrer: under it a browser sends the consent form with "Origin:
        # null", which the guard above refuses; same-origin still tells no other site
        # where a participant came from
        response.headers["Referrer-Policy"] = "same-origin"
        response.headers["X-Frame-Options"] = "DENY"
        if not path.startswith("/study/static/"):
            response.headers["Cache-Control"] = "no-store"
        return response

    @pages.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, error: StarletteHTTPException) -> Response:
        return refusal(request.url.path, error.status_code, str(error.detail), "Not found")

    @pages.exception_handler(Exception)
    async def crashed(request: Request, error: Exception) -> Response:
        return refusal(request.url.path, 500, "internal error (see the server's log)", "Error")

    def participant_of(request: Request) -> Participant | None:
        return _participant(server, request, cookie)

    def admin_of(request: Request) -> bool:
        return any(server.is_admin(t) for t in given_tokens(request, admin_cookie))

    def no_participant(request: Request) -> Response:
        """Why a request that needs a participant's token is refused."""
        path = request.url.path
        if admin_of(request):
            return refusal(
                path,
                403,
                "the researcher's token opens the researcher's page "
                "(/study/admin) only, not a participant's trial",
            )
        return refusal(
            path,
            401,
            "token missing or wrong: open the study link (or your own link) again",
            "Open the study link",
        )

    # --- arrivals ----------------------------------------------------------------------

    @pages.get("/study")
    def arrive(request: Request) -> Response:
        platform_id = request.query_params.get(study.participant_param)
        if platform_id is not None and not _valid(PLATFORM_ID, platform_id):
            return refusal(
                "/study",
                400,
                f"{study.participant_param}: not an id this study takes "
                "(1 to 128 letters, digits, '.', ':', '@', '-' or '_')",
                "Not a valid id",
            )
        known = server.by_platform(platform_id) if platform_id else participant_of(request)
        if known is not None:
            # a page, not a redirect: arriving from the platform is a cross-site
            # navigation, after which a strict cookie is sent only from a click here
            return welcome(request, known)
        if server.is_full():
            return _full()
        arrival = secrets.token_urlsafe(24)
        return HTMLResponse(consent_page(study, arrival, platform_id))

    @pages.post("/study/consent")
    async def consent(request: Request) -> Response:
        form = await _form(request)
        if isinstance(form, str):
            return refusal("/study/consent", 422, form, "Not understood")
        participant = await run_in_threadpool(server.arrive, form.arrival, form.platform_id)
        if participant is None:
            return _full()
        return _enter(participant, "/study/welcome")

    def _enter(participant: Participant, to: str) -> Response:
        token, _ = server.tokens(participant)
        response = RedirectResponse(to, status_code=303)
        set_token_cookie(response, cookie, token, secure=access.secure)
        return response

    def _full() -> Response:
        return refusal(
            "/study",
            409,
            "This study has all the participants it needs; thank you for your interest.",
            "The study is full",
        )

    @pages.get("/study/welcome")
    def welcome_back(request: Request) -> Response:
        participant = participant_of(request)
        if participant is None:
            return no_participant(request)
        return welcome(request, participant)

    def welcome(request: Request, participant: Participant) -> Response:
        """The participant's pseudonym and own link; their cookie is set (again)."""
        if server.state(participant).timed_out:
            return refusal(request.url.path, 403, time_up, "Time is up")
        token, _ = server.tokens(participant)
        # behind a proxy the request's own URL is the proxy's way in, not the browser's
        link = f"{access.base(str(request.base_url).rstrip('/'))}/?token={token}"
        response = HTMLResponse(welcome_page(participant.pseudonym, link))
        set_token_cookie(response, cookie, token, secure=access.secure)
        return response

    # --- a participant ----------------------------------------------------------------------

    @pages.get("/")
    def trial(request: Request) -> Response:
        participant = participant_of(request)
        if participant is None:
            return no_participant(request)
        server.seen(participant)
        token, csrf = server.tokens(participant)
        if request.query_params.get("token"):
            # first visit with their own link: the token becomes a cookie, the URL clean
            response = RedirectResponse("/", status_code=303)
            set_token_cookie(response, cookie, token, secure=access.secure)
            return response
        state = server.state(participant)
        if state.timed_out:
            return refusal("/", 403, time_up, "Time is up")
        if state.state == "done":
            return RedirectResponse("/study/done", status_code=303)
        return HTMLResponse(trial_page(index, csrf))

    @pages.get("/study/me.json")
    def me(request: Request) -> Response:
        participant = participant_of(request)
        if participant is None:
            return no_participant(request)
        server.seen(participant)
        state = server.state(participant)
        return JSONResponse(
            {
                "pseudonym": participant.pseudonym,
                "state": state.state,
                "timed_out": state.timed_out,
                "minutes": round(state.minutes, 2),
                "minutes_left": _rounded(state.minutes_left),
                "answers": state.progress.answers,
                "next": _next_page(state),
            }
        )

    @pages.get("/study/done")
    def done(request: Request) -> Response:
        participant = participant_of(request)
        if participant is None:
            return no_participant(request)
        state = server.state(participant)
        if state.timed_out:
            return refusal("/study/done", 403, time_up, "Time is up")
        if state.state != "done":
            return refusal(
                "/study/done",
                409,
                "Your part of the study is not done yet: go back to the robots (/) and answer on.",
                "Not done yet",
            )
        if study.completion_url is not None:
            return RedirectResponse(study.completion_url, status_code=303)
        return HTMLResponse(done_page(study.completion_code or ""))

    # --- the researcher ----------------------------------------------------------------------

    def researcher(request: Request) -> Response | None:
        """None for the researcher's token; else the refusal."""
        if admin_of(request):
            return None
        path = request.url.path
        if participant_of(request) is not None:
            return refusal(path, 403, "a participant's token does not open the researcher's page")
        return refusal(
            path,
            401,
            "the researcher's token missing or wrong: open the "
            "researcher's link prefevo study printed",
        )

    @pages.get("/study/admin")
    def admin(request: Request) -> Response:
        refused = researcher(request)
        if refused is not None:
            return refused
        if request.query_params.get("token"):
            response = RedirectResponse("/study/admin", status_code=303)
            token = request.query_params["token"]
            set_token_cookie(response, admin_cookie, token, secure=access.secure, path="/study")
            return response
        return HTMLResponse(admin_page(server.summary()))

    @pages.get("/study/admin/status.json")
    def admin_status(request: Request) -> Response:
        return researcher(request) or JSONResponse(server.summary())

    @pages.get("/study/admin/export.csv")
    def admin_export(request: Request) -> Response:
        refused = researcher(request)
        if refused is not None:
            return refused
        return Response(
            rows_csv(server.rows()),
            media_type="text/csv; charset=utf-8",
            headers={
                "Content-Disposition": f'attachment; filename="{study.name}-participants.csv"'
            },
        )

    pages.mount("/study/static", StaticFiles(directory=STUDY_STATIC), name="study-static")

    # --- what a participant's trial would answer, refused ---------------------------------------

    @pages.api_route("/{rest:path}", methods=["GET", "HEAD", "POST", "PUT", "PATCH", "DELETE"])
    def refused(request: Request) -> Response:
        participant = participant_of(request)
        path = request.url.path
        if participant is None:
            return no_participant(request)
        state = server.state(participant)
        if state.timed_out:
            return refusal(path, 403, time_up, "Time is up")
        if state.state == "done" and request.method not in SAFE_METHODS:
            return refusal(path, 409, "your part of the study is done: nothing more to change")
        return refusal(path, 404, "not found", "Not found")

    return pages


def _rounded(minutes: float | None) -> float | None:
    return None if minutes is None else round(minutes, 2)


def _next_page(state: ParticipantState) -> str | None:
    """Where the banner sends a participant: to their completion once their trial is
    done, to the page that says their time is up; None: they stay."""
    if state.state == "done":
        return "/study/done"
    return "/" if state.timed_out else None


def _body_fits(request: Request) -> bool:
    length = request.headers.get("content-length")
    return length is not None and length.isdigit() and int(length) <= MAX_BODY


def _valid(pattern: str, value: str) -> bool:
    return re.fullmatch(pattern, value) is not None


async def _form(request: Request) -> ConsentIn | str:
    """The consent form, or the one line that says what is wrong with it."""
    kind = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if kind != "application/x-www-form-urlencoded":
        return "the consent must be sent as a form (application/x-www-form-urlencoded)"
    try:
        fields = parse_qs((await request.body()).decode("utf-8"), strict_parsing=False)
    except UnicodeDecodeError:
        return "the form is not UTF-8"
    repeated = sorted(name for name, values in fields.items() if len(values) != 1)
    if repeated:
        return f"{', '.join(repeated)}: given more than once"
    try:
        return ConsentIn.model_validate({name: values[0] for name, values in fields.items()})
    except ValidationError as error:
        problems = []
        for item in error.errors():
            where = ".".join(str(p) for p in item["loc"]) or "form"
            message = "unknown field" if item["type"] == "extra_forbidden" else item["msg"]
            problems.append(f"{where}: {message}")
        return "; ".join(problems)


__all__ = ["ConsentIn", "admin_cookie_name", "create_study_app", "study_pages"]
