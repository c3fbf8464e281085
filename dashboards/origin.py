"""Which web pages may talk to a dashboard: the websocket's ``Origin`` must be the page the
dashboard served itself.

A page on another site, open in the operator's browser, can open a websocket to
``ws://127.0.0.1:PORT`` (browsers do not apply the same-origin policy to websockets), and with
DNS rebinding even under a name of its own. So every websocket upgrade is refused (403) unless
its ``Origin`` is ``http://`` + the request's own ``Host`` and that host is an IP address,
``localhost`` or the name the dashboard was told to serve (``--host``).

With a per-run ``token`` (the live dashboard's, in the URL it prints: ``/?token=…``), the page
loaded with that token gets it as a same-site cookie, and a websocket without the cookie is
refused too: another user of the machine, or of its network with ``--host``, cannot drive it.

Viser has no hook for this; ``guard_origins`` wraps the ``websockets`` server it starts, in the
dashboard's own process, and chains viser's HTTP handler after the check.
"""

from __future__ import annotations

import functools
import hmac
import http
import ipaddress
from http.cookies import CookieError, SimpleCookie
from urllib.parse import parse_qs, urlsplit

import websockets.asyncio.server
from websockets.datastructures import Headers, MultipleValuesError
from websockets.http11 import Response

REFUSED = Response(http.HTTPStatus.FORBIDDEN, "Forbidden", Headers(), b"cross-origin websocket refused\n")
NO_TOKEN = Response(http.HTTPStatus.FORBIDDEN, "Forbidden", Headers(),
                    b"open the dashboard with the URL hound-deploy printed (it carries this run's token)\n")
COOKIE = "hound_dashboard"


def _cookie_token(headers) -> str | None:
    jar = SimpleCookie()
    try:
        jar.load(headers.get("Cookie", ""))
    except (CookieError, MultipleValuesError):  # a malformed or doubled cookie header is no token
        return None
    return jar[COOKIE].value if COOKIE in jar else None


def _same(a: str | None, b: str) -> bool:
    return a is not None and hmac.compare_digest(a.encode(), b.encode())


def _host_name(host_header: str) -> str:
    return urlsplit(f"//{host_header}").hostname or ""


def allowed(origin: str | None, host_header: str | None, served_names: set[str]) -> bool:
    """Whether a websocket upgrade with these headers comes from the dashboard's own page."""
    if not origin or not host_header or origin != f"http://{host_header}":
        return False
    name = _host_name(host_header)
    if name in served_names or name == "localhost":
        return True
    try:
        ipaddress.ip_address(name)
        return True
    except ValueError:
        return False


def guard_origins(served_host: str, token: str | None = None) -> None:
    """From now on, servers started by ``websockets.asyncio.server.serve`` in this process refuse
    websocket upgrades that ``allowed`` refuses (and, with ``token``, those without its cookie).
    Call once, before the viser server starts."""
    serve = websockets.asyncio.server.serve
    if getattr(serve, "hound_guarded", False):
        return
    names = {served_host}

    @functools.wraps(serve)
    def guarded(*args, process_request=None, **kwargs):
        def check(connection, request):
            if request.headers.get("Upgrade", "").lower() == "websocket":
                try:
                    origin, host = request.headers.get("Origin"), request.headers.get("Host")
                except MultipleValuesError:  # two Origin or Host headers: no one's page
                    return REFUSED
                if not allowed(origin, host, names):
                    return REFUSED
                if token is not None and not _same(_cookie_token(request.headers), token):
                    return NO_TOKEN
                return None
            response = process_request(connection, request) if process_request is not None else None
            query = parse_qs(urlsplit(request.path).query)
            if token is not None and response is not None and _same((query.get("token") or [None])[0], token):
                response.headers["Set-Cookie"] = f"{COOKIE}={token}; Path=/; SameSite=Strict; HttpOnly"
            return response

        return serve(*args, process_request=check, **kwargs)

    guarded.hound_guarded = True
    websockets.asyncio.server.serve = guarded
