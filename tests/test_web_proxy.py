"""``prefevo serve`` and ``prefevo study`` behind an HTTPS reverse proxy (``--public-url``):
the browser's host and origin accepted, other schemes and hosts refused, the printed
links and the participant's own link on the public URL, cookies ``Secure`` under
https; and without the option, the public origin refused as before."""

from __future__ import annotations

import re

import pytest

pytest.importorskip("fastapi")

from fastapi.testclient import TestClient  # noqa: E402

from prefevo.cli import main  # noqa: E402
from prefevo.web.access import Access, PublicURL, allowed_hosts, public_url  # noqa: E402
from prefevo.web.app import create_app  # noqa: E402
from prefevo.web.session import Session  # noqa: E402
from study_helpers import COOKIE, small_study, study_raw, toml_text  # noqa: E402
from web_helpers import BASE, CSRF, PORT, TOKEN, web_config  # noqa: E402

PUBLIC = "https://study.example.org"
HOSTS = allowed_hosts("127.0.0.1", PORT)


# --- the URL ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "origin", "netloc"),
    [
        ("https://study.example.org", PUBLIC, "study.example.org"),
        ("https://study.example.org/", PUBLIC, "study.example.org"),
        ("HTTPS://Study.Example.ORG:443/", PUBLIC, "study.example.org"),
        ("https://example.org:8443/", "https://example.org:8443", "example.org:8443"),
        ("http://box.lan:80", "http://box.lan", "box.lan"),
        ("http://10.0.0.5:8080", "http://10.0.0.5:8080", "10.0.0.5:8080"),
        ("https://[2001:DB8::1]:8443", "https://[2001:db8::1]:8443", "[2001:db8::1]:8443"),
    ],
)
def test_a_public_url_gives_the_origin_browsers_send(text, origin, netloc):
    url = public_url(text)
    assert url.origin == origin and url.netloc == netloc
    assert url.secure == origin.startswith("https:")


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("study.example.org", "http:// or https://"),
        ("ftp://study.example.org", "http:// or https://"),
        ("https://", "must name a host"),
        ("https://:8443", "must name a host"),
        ("https://study.example.org/prolific", "must not have a path"),
        ("https://study.example.org/?a=1", "query"),
        ("https://study.example.org?", "query"),
        ("https://study.example.org/#top", "fragment"),
        ("https://me:secret@study.example.org", "user name or password"),
        ("https://me@study.example.org", "user name or password"),
        ("https://study.example.org:0", "port in 1..65535"),
        ("https://study.example.org:99999", "port in 1..65535"),
        ("https://study.example.org:https", "port in 1..65535"),
        ("https://study_example.org", "letters, digits"),
        ("https://-study.example.org", "letters, digits"),
        ("https://[not-v6]:8443", "IPv6"),
        ("https://[::1]junk", "IPv6"),
        ("https://[10.0.0.1]", "brackets"),
        ("https://[::1", "is not a URL"),
        ("https://study.example.org /", "without spaces"),
        ("", "without spaces"),
    ],
)
def test_a_bad_public_url_says_what_is_wrong(text, says):
    with pytest.raises(ValueError, match=re.escape(says)):
        public_url(text)


def test_access_takes_the_public_host_and_origin_with_its_scheme_only():
    plain = Access.of(HOSTS)
    assert plain.origins == {f"http://{h}" for h in HOSTS} and not plain.secure
    behind = Access.of(HOSTS, public_url("https://example.org:8443"))
    assert behind.secure and behind.hosts == HOSTS | {"example.org:8443", "example.org"}
    assert behind.origins == plain.origins | {"https://example.org:8443"}
    assert behind.refusal("example.org:8443", "https://example.org:8443") is None
    for origin in ("http://example.org:8443", "https://example.org", "https://evil.example"):
        assert "not allowed" in (behind.refusal("example.org:8443", origin) or "")
    assert "not this server" in (behind.refusal("evil.example", None) or "")


# --- prefevo serve's app -------------------------------------------------------------


@pytest.fixture
def session(tmp_path):
    session = Session(web_config(), tmp_path / "s.db")  # not started: the guards suffice
    yield session
    session.close()


def app_client(session: Session, public: PublicURL | None) -> TestClient:
    app = create_app(session, token=TOKEN, csrf_token=CSRF, hosts=HOSTS, port=PORT, public=public)
    return TestClient(app, base_url=BASE)


def scene(client: TestClient, host: str, origin: str | None) -> int:
    headers = {"Host": host, "Authorization": f"token {TOKEN}"}
    if origin is not None:
        headers["Origin"] = origin
    return client.get("/api/scene", headers=headers).status_code


def test_the_public_origin_is_accepted_with_the_option_and_refused_without(session):
    proxied = f"127.0.0.1:{PORT}"  # nginx's proxy_pass sends its upstream as the Host
    with app_client(session, None) as client:
        assert scene(client, proxied, PUBLIC) == 403
        assert scene(client, "study.example.org", None) == 403
        assert scene(client, proxied, BASE) == 200  # as before
    with app_client(session, public_url(PUBLIC)) as client:
        assert scene(client, proxied, PUBLIC) == 200
        assert scene(client, "study.example.org", PUBLIC) == 200  # Caddy passes it on
        assert scene(client, proxied, BASE) == 200  # this machine, plain HTTP: still
        for wrong in ("http://study.example.org", "https://study.example.org:8443"):
            assert scene(client, "study.example.org", wrong) == 403, wrong
        assert scene(client, "evil.example", PUBLIC) == 403


@pytest.mark.parametrize(
    ("public", "secure"), [(None, False), ("http://box.lan", False), (PUBLIC, True)]
)
def test_the_cookie_is_secure_under_https(session, public, secure):
    url = None if public is None else public_url(public)
    with app_client(session, url) as client:
        first = client.get(f"/?token={TOKEN}", follow_redirects=False)
        assert first.status_code == 303
        cookie = first.headers["set-cookie"].lower()
        assert "httponly" in cookie and "samesite=strict" in cookie
        assert ("; secure" in cookie) is secure, cookie


# --- prefevo study's pages -------------------------------------------------------------


def consent(client: TestClient, origin: str):
    page = client.get("/study").text
    (arrival,) = re.findall(r'name="arrival" value="([^"]+)"', page)
    return client.post(
        "/study/consent",
        data={"agree": "yes", "arrival": arrival},
        headers={"Origin": origin},
        follow_redirects=False,
    )


def test_a_study_behind_the_proxy_takes_the_consent_with_a_secure_cookie(tmp_path):
    from prefevo.web.study.app import create_study_app
    from prefevo.web.study.server import StudyServer

    for public in (None, public_url(PUBLIC)):
        server = StudyServer(
            small_study(),
            tmp_path / f"{public is None}.db",
            hosts=HOSTS,
            port=PORT,
            public=public,
            threads=1,
        )
        try:
            # the browser's way in: over https (its Secure cookie sent back) to the
            # public host, which a proxy such as Caddy passes on
            base = BASE if public is None else PUBLIC
            with TestClient(create_study_app(server), base_url=base) as client:
                response = consent(client, PUBLIC)
                if public is None:
                    assert response.status_code == 403 and server.participants() == []
                    assert consent(client, BASE).status_code == 303  # as before
                    continue
                assert response.status_code == 303, response.text
                cookie = response.headers["set-cookie"].lower()
                assert cookie.startswith(COOKIE.lower()) and "; secure" in cookie
                welcome = client.get("/study/welcome").text
                # the participant's own link: the browser's URL, not the proxy's way in
                (link,) = re.findall(r'(https?://[^"<\s]+\?token=[^"<\s]+)', welcome)
                assert link.startswith(f"{PUBLIC}/?token="), link
                client.cookies.clear()  # another arrival, from a page over http
                refused = consent(client, "http://study.example.org")
                assert refused.status_code == 403 and len(server.participants()) == 1
        finally:
            server.close()


# --- the commands ----------------------------------------------------------------------


def test_serve_prints_the_public_link_and_its_app_takes_the_public_origin(
    tmp_path, monkeypatch, capsys
):
    import uvicorn

    seen = []

    def run(self, sockets=None):  # in place of serving: ask the app the command made
        with TestClient(self.config.app, base_url=BASE) as client:
            seen.append(scene(client, "study.example.org", PUBLIC))
            seen.append(scene(client, "study.example.org", "http://study.example.org"))

    monkeypatch.setattr(uvicorn.Server, "run", run)
    monkeypatch.setattr("prefevo.web.app.session_tokens", lambda session: (TOKEN, CSRF))
    argv = ["serve", "--db", str(tmp_path / "s.db"), "--port", "0", "--population", "4"]
    assert main([*argv, "--generations", "2", "--public-url", "https://Study.Example.org/"]) == 0
    out = capsys.readouterr().out
    assert re.search(
        r"Open this link in a browser:  https://study\.example\.org/\?token=\S+\n", out
    )
    assert "http://" not in out
    assert seen == [200, 403]


def test_serve_prints_its_link_on_the_first_allowed_host(tmp_path, monkeypatch, capsys):
    # --host 0.0.0.0 is where it listens, not a name another machine can open
    import uvicorn

    monkeypatch.setattr(uvicorn.Server, "run", lambda self, sockets=None: None)
    argv = ["serve", "--db", str(tmp_path / "s.db"), "--port", "0", "--population", "4"]
    argv += ["--generations", "2", "--host", "0.0.0.0", "--allow-host", "box.lan"]
    assert main(argv) == 0
    assert re.search(
        r"Open this link in a browser:  http://box\.lan:\d+/\?token=\S+\n", capsys.readouterr().out
    )


def test_study_prints_its_links_on_the_public_url(tmp_path, monkeypatch, capsys):
    import uvicorn

    monkeypatch.setattr(uvicorn.Server, "run", lambda self, sockets=None: None)
    path, db = tmp_path / "study.toml", tmp_path / "study.db"
    path.write_text(toml_text(study_raw()))
    argv = ["study", str(path), "--db", str(db), "--port", "0", "--allow-host", "box.lan"]
    assert main([*argv, "--public-url", "https://example.org:8443"]) == 0
    out = capsys.readouterr().out
    assert "The study link, for every participant:  https://example.org:8443/study\n" in out
    assert re.search(
        r"researcher's page, yours alone:  https://example\.org:8443/study/admin"
        r"\?token=\S+\n",
        out,
    )
    assert "http://" not in out
    # without it, as before: the first --allow-host names the links
    assert main(argv) == 0
    assert re.search(r"  http://box\.lan:\d+/study\n", capsys.readouterr().out)


@pytest.mark.parametrize("command", ["serve", "study"])
@pytest.mark.parametrize(
    ("url", "says"),
    [("ftp://study.example.org", "http:// or https://"), ("https://x.org/p", "path")],
)
def test_a_bad_public_url_is_one_line_exit_2_naming_the_option(
    command, url, says, tmp_path, capsys
):
    path = tmp_path / "study.toml"
    path.write_text(toml_text(study_raw()))
    first = ["study", str(path)] if command == "study" else ["serve"]
    argv = [*first, "--db", str(tmp_path / "s.db"), "--port", "0", "--public-url", url]
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(f"prefevo {command}: error: argument --public-url: ") and says in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["study.toml"]


def test_the_pages_words_for_a_stopped_server_fit_a_participant_too():
    """A study's participant runs no command: the status line when the server is away
    or no longer knows the page must not tell them to run ``prefevo serve``."""
    from prefevo.web.app import STATIC

    script = (STATIC / "app.js").read_text(encoding="utf-8")
    table = script[script.index("const STATUS_TEXT = {") :]
    table = table[: table.index("\n};")]
    texts = {
        key: "".join(re.findall(r'"([^"]*)"', value))
        for key, value in re.findall(r"\n  (offline|unknown):\n(.*?),(?=\n  \S)", table, re.S)
    }
    assert set(texts) == {"offline", "unknown"}
    assert texts["offline"].startswith("Cannot reach the server. Your answers so far are kept")
    assert "tell them" in texts["offline"] and "open your link again" in texts["unknown"]
    assert not any("prefevo" in text for text in texts.values()), texts
