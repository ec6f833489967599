"""Who the guards of ``prefevo serve`` and ``prefevo study`` let in: the ``Host`` and
``Origin`` values they accept, and whether their cookies are ``Secure``.

One place for both commands (and both apps, :mod:`prefevo.web.app` and
:mod:`prefevo.web.study.app`): the names the server listens on and may be reached by
(:func:`allowed_hosts`), and the URL its participants' browsers use when it runs
behind a reverse proxy (:class:`PublicURL`, ``--public-url``), make one
:class:`Access`. Plain Python: the command line parses ``--public-url`` with it before
FastAPI is imported.
"""

from __future__ import annotations

import ipaddress
import re
from collections.abc import Iterable
from dataclasses import dataclass
from urllib.parse import urlsplit

SCHEMES = {"http": 80, "https": 443}
"""The schemes a public URL may have, with the port a browser leaves out of it."""
_LABEL = re.compile(r"(?!-)[a-z0-9-]{1,63}(?<!-)")


def allowed_hosts(host: str, port: int, extra: Iterable[str] = ()) -> set[str]:
    """``Host`` header values this server answers to: the bind address, the loopback
    names, and any names given; each with the port (and without it on port 80)."""
    names = {host, "127.0.0.1", "localhost", "[::1]", *extra}
    names = {f"[{n}]" if ":" in n and not n.startswith("[") else n for n in names}
    found = {f"{n}:{port}".lower() for n in names}
    if port == 80:
        found |= {n.lower() for n in names}
    return found


@dataclass(frozen=True)
class PublicURL:
    """The URL the browsers use, where a reverse proxy stands in front of the server
    (``https://study.example.org``): :func:`public_url` makes one from the text."""

    scheme: str
    """``http`` or ``https``."""
    host: str
    """The host name in lower case, or an IP address (IPv6 in brackets)."""
    port: int | None
    """The port, None for the scheme's default (as browsers leave it out)."""

    @property
    def netloc(self) -> str:
        """``host[:port]``, as a browser sends it in ``Host``."""
        return self.host if self.port is None else f"{self.host}:{self.port}"

    @property
    def origin(self) -> str:
        """``scheme://host[:port]``, as a browser sends it in ``Origin``."""
        return f"{self.scheme}://{self.netloc}"

    @property
    def secure(self) -> bool:
        return self.scheme == "https"


def public_url(text: str) -> PublicURL:
    """``--public-url``: scheme http or https, a host, an optional port, no path beyond
    ``/``, no query, fragment or user name. A ValueError says what is wrong."""
    if not text or any(c.isspace() for c in text):
        raise ValueError(
            f"must be a URL without spaces, such as https://study.example.org, got {text!r}"
        )
    try:
        parts = urlsplit(text)
    except ValueError as error:  # urllib's own checks of brackets
        raise ValueError(f"is not a URL ({error}), got {text!r}") from None
    scheme = parts.scheme.lower()
    if scheme not in SCHEMES:
        raise ValueError(f"must begin with http:// or https://, got {text!r}")
    if "@" in parts.netloc:
        raise ValueError(f"must not hold a user name or password, got {text!r}")
    if "?" in text or "#" in text:
        raise ValueError(f"must not have a query (?...) or a fragment (#...), got {text!r}")
    if parts.path not in ("", "/"):
        raise ValueError(
            f"must not have a path ({parts.path!r}): serve the proxy's root, got {text!r}"
        )
    host = _host(parts.netloc, text)
    try:
        port = parts.port
    except ValueError:
        port = -1
    if port is not None and not 1 <= port <= 65535:
        raise ValueError(f"must have a port in 1..65535, if any, got {text!r}")
    return PublicURL(scheme, host, None if port == SCHEMES[scheme] else port)


def _host(netloc: str, text: str) -> str:
    """The host of ``netloc`` (``host[:port]``), checked: a name, an IPv4 address or an
    IPv6 address in brackets."""
    if netloc.startswith("["):
        inside, bracket, rest = netloc[1:].partition("]")
        try:
            if not bracket or rest[:1] not in ("", ":"):
                raise ValueError
            if ipaddress.ip_address(inside).version != 6:
                raise ValueError
        except ValueError:
            raise ValueError(f"must have an IPv6 address in brackets, got {text!r}") from None
        return f"[{inside.lower()}]"
    host = netloc.rpartition(":")[0] if ":" in netloc else netloc
    host = host.lower()
    if not host:
        raise ValueError(f"must name a host, such as https://study.example.org, got {text!r}")
    if not all(_LABEL.fullmatch(label) for label in host.removesuffix(".").split(".")):
        raise ValueError(f"must name a host of letters, digits, '-' and '.', got {text!r}")
    return host


@dataclass(frozen=True)
class Access:
    """What a server's guards accept: :meth:`of` makes it."""

    hosts: frozenset[str]
    """``Host`` header values (lower case)."""
    origins: frozenset[str]
    """``Origin`` header values (lower case); a request without one passes."""
    public: PublicURL | None = None
    """The URL the browsers use, if given: its links are built on it."""

    @classmethod
    def of(cls, hosts: Iterable[str], public: PublicURL | None = None) -> Access:
        """``hosts`` (:func:`allowed_hosts`) reached over plain HTTP, and the public URL's
        host: its ``host[:port]`` (the browser's ``Host``, which a proxy may pass on) and,
        with a port, its bare name (nginx's ``$host`` drops the port). The public URL's
        origin is accepted with its own scheme only."""
        hosts = {h.lower() for h in hosts}
        origins = {f"http://{h}" for h in hosts}
        if public is not None:
            hosts |= {public.netloc, public.host}
            origins.add(public.origin)
        return cls(frozenset(hosts), frozenset(origins), public)

    @property
    def secure(self) -> bool:
        """Whether cookies are set ``Secure``: the browsers reach the server by HTTPS."""
        return self.public is not None and self.public.secure

    def refusal(self, host: str, origin: str | None) -> str | None:
        """Why a request with these ``Host`` and ``Origin`` headers is refused, or None."""
        if host.lower() not in self.hosts:
            return f"refused: Host {host.lower()!r} is not this server"
        if origin is not None and origin.lower() not in self.origins:
            return f"refused: requests from {origin!r} are not allowed"
        return None

    def base(self, fallback: str) -> str:
        """Where links begin: the public URL's origin, else ``fallback``."""
        return fallback if self.public is None else self.public.origin


__all__ = ["SCHEMES", "Access", "PublicURL", "allowed_hosts", "public_url"]
