"""Where ``prefevo serve`` and ``prefevo study`` listen, whom they answer, and the
links they print: their shared options ``--host``, ``--port``, ``--allow-host`` and
``--public-url`` (:func:`add_listen_options`), the socket (:func:`bind`), and the
``Host``/``Origin`` values their guards accept (:func:`access`, made by
:mod:`prefevo.web.access`, which the apps use too)."""

from __future__ import annotations

import argparse
import ipaddress
import socket
import sys
from typing import Any

from prefevo.errors import UsageError
from prefevo.web.access import PublicURL, allowed_hosts, public_url

DEFAULT_PORT = 8765


def public_url_arg(text: str) -> PublicURL:
    """argparse's type of ``--public-url``: one line for what is wrong with it."""
    try:
        return public_url(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def add_listen_options(parser: Any, *, allow_host_help: str) -> None:
    """``--host``, ``--port``, ``--allow-host NAME`` (repeatable) and ``--public-url URL``."""
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on")
    parser.add_argument(
        "--port", type=int, default=DEFAULT_PORT, help=f"default {DEFAULT_PORT}; 0 picks one"
    )
    parser.add_argument(
        "--allow-host", action="append", default=[], metavar="NAME", help=allow_host_help
    )
    parser.add_argument(
        "--public-url",
        type=public_url_arg,
        metavar="URL",
        help="the URL the browsers use when a reverse proxy stands in front of this server, "
        "e.g. https://study.example.org: its host and origin are accepted, the printed "
        "links are built on it, and with https the cookies are Secure (docs/web.md)",
    )


def access(args: argparse.Namespace, port: int) -> tuple[set[str], PublicURL | None]:
    """The ``hosts`` and ``public`` an app takes (:meth:`prefevo.web.access.Access.of`)."""
    return allowed_hosts(args.host, port, args.allow_host), args.public_url


def link_base(args: argparse.Namespace, port: int, names: list[str] | None = None) -> str:
    """Where the printed links begin: ``--public-url``'s origin; else plain HTTP to the
    first of ``names`` (``--allow-host``: the name others reach this machine by), or
    to ``--host``."""
    if args.public_url is not None:
        return str(args.public_url.origin)
    return f"http://{url_host((names or [args.host])[0])}:{port}"


def warn_beyond_this_machine(command: str, host: str, guard: str) -> None:
    """The warning for a ``--host`` that lets other machines in; ``guard``: what then
    keeps them out."""
    if not is_loopback(host):
        sys.stderr.write(
            f"prefevo {command}: warning: listening on {host}, beyond this machine; {guard}\n"
        )


def url_host(host: str) -> str:
    """The host as a link names it: the loopback address for "listen on every
    address", an IPv6 address in brackets."""
    try:
        address = ipaddress.ip_address(host)
    except ValueError:
        return host
    if address.is_unspecified:
        return "127.0.0.1"
    return f"[{host}]" if address.version == 6 else host


def is_loopback(host: str) -> bool:
    """Whether ``--host`` keeps the server to this machine."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def bind(host: str, port: int) -> socket.socket:
    """A listening socket, so that the URL is printed only once the port is ours."""
    if not 0 <= port <= 65535:
        raise UsageError(f"--port must be in 0..65535, got {port}")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as error:
        raise UsageError(f"cannot resolve --host {host!r}: {error}") from None
    family, _, _, _, address = infos[0]
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(address)
    except OSError as error:
        sock.close()
        raise UsageError(f"cannot listen on {host}:{port}: {error.strerror}") from None
    sock.listen(128)
    sock.set_inheritable(True)
    return sock


__all__ = [
    "DEFAULT_PORT",
    "access",
    "add_listen_options",
    "bind",
    "is_loopback",
    "link_base",
    "public_url_arg",
    "url_host",
    "warn_beyond_this_machine",
]
