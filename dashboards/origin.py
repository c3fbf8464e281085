"""Which web pages may talk to a dashboard: the websocket's ``Origin`` must be the page the
dashboard served itself.

A page on another site, open in the operator's browser, can open a websocket to
``ws://127.0.0.1:PORT`` (browsers do not apply the same-origin policy to websockets), and with
DNS rebinding even under a name of its own. So every websocket upgrade is refused (403) unless
its ``Origin`` is ``http://`` + the request's own ``Host`` and that host is an IP address,
``localhost`` or the name the dashboard was told to serve (``--host``). Viser has no hook for
this; ``guard_origins`` wraps the ``websockets`` server it starts, in the dashboard's own
process, and chains viser's HTTP handler after the check.
"""

from __future__ import annotations

import functools
import http
import ipaddress
from urllib.parse import urlsplit

import websockets.asyncio.server
from websockets.datastructures import Headers
from websockets.http11 import Response

REFUSED = Response(http.HTTPStatus.FORBIDDEN, "Forbidden", Headers(), b"cross-origin websocket refused\n")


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


def guard_origins(served_host: str) -> None:
    """From now on, servers started by ``websockets.asyncio.server.serve`` in this process refuse
    websocket upgrades that ``allowed`` refuses. Call once, before the viser server starts."""
    serve = websockets.asyncio.server.serve
    if getattr(serve, "hound_guarded", False):
        return
    names = {served_host}

    @functools.wraps(serve)
    def guarded(*args, process_request=None, **kwargs):
        def check(connection, request):
            if request.headers.get("Upgrade", "").lower() == "websocket" and not allowed(
                    request.headers.get("Origin"), request.headers.get("Host"), names):
                return REFUSED
            return process_request(connection, request) if process_request is not None else None

        return serve(*args, process_request=check, **kwargs)

    guarded.hound_guarded = True
    websockets.asyncio.server.serve = guarded
