"""Who may drive the studio: its own origin and host names, a token per run, and only the
values the server offered.

A web page the user visits can open ``ws://127.0.0.1:PORT`` from inside the user's browser
(cross-site websocket hijacking; with DNS rebinding it can even name its own host). So, as
Jupyter does, every request (the page and the websocket) must

- carry a ``Host`` header naming this machine (127.0.0.1, localhost, ::1) or what ``--host``
  names (any host when it binds every address: the token is the guard there);
- carry no ``Origin`` but the studio's own (a browser always sends one on a websocket; a
  foreign page's, ``null`` and ``file://`` are refused);
- carry the run's token: ``?token=T`` in the URL the CLI prints, which the page's answer
  turns into an HttpOnly, SameSite=Strict cookie that the page's websocket then sends.

viser 1.1.1 offers no hook into its websocket handshake, so :func:`open_server` passes its
own ``process_request`` into the ``websockets`` server viser starts (the pin in
pyproject.toml keeps that true) and refuses to serve at all if that did not happen.
:func:`check_inputs` then drops any GUI update a client sends that the server did not offer:
a property other than the value, a value of a disabled input, a dropdown value not among its
options, a number outside its bounds.
"""

from __future__ import annotations

import hmac
import http
import math
import secrets
import threading
from dataclasses import dataclass
from urllib.parse import parse_qs, urlsplit

LOCAL_NAMES = frozenset({"127.0.0.1", "localhost", "::1"})
WILDCARDS = frozenset({"", "0.0.0.0", "::"})
MAX_TEXT = 10_000  # characters in one text field (a key frame's name, a path)
_PATCH = threading.Lock()


@dataclass(frozen=True)
class Access:
    """What a request must show. ``token`` None: no token asked (``--no-token``)."""

    token: str | None
    host: str = "127.0.0.1"

    @classmethod
    def new(cls, host: str = "127.0.0.1", token: bool = True) -> Access:
        return cls(secrets.token_urlsafe(24) if token else None, host)

    def url(self, port: int) -> str:
        """The URL to print and open: the bound host (this machine for a wildcard)."""
        name = "127.0.0.1" if self.host in WILDCARDS else self.host
        if ":" in name:
            name = f"[{name}]"
        query = f"?token={self.token}" if self.token else ""
        return f"http://{name}:{port}/{query}"

    def cookie_name(self, port: int) -> str:
        return f"kfstudio-token-{port}"  # per port: cookies are shared by every port of a host

    def _host_allowed(self, name: str) -> bool:
        if self.host in WILDCARDS:
            return True
        return name in LOCAL_NAMES or name == self.host.lower()

    def refusal(self, headers, path: str, port: int) -> str | None:
        """Why a request (its headers, its path with query) is refused; None if it may pass."""
        hosts, origins = _all(headers, "Host"), _all(headers, "Origin")
        if len(hosts) != 1:
            return "no Host header" if not hosts else "more than one Host header"
        if len(origins) > 1:
            return "more than one Origin header"
        host = hosts[0]
        name = _host_name(host)
        if name is None or not self._host_allowed(name):
            return f"host {host!r} is not this studio's"
        origin = origins[0] if origins else None
        if origin is not None and not self._origin_allowed(origin, name, port):
            return f"origin {origin!r} is not this studio's"
        if self.token is None:
            return None
        given = _query_token(path) or _cookie(headers, self.cookie_name(port))
        if given is None:
            return "no access token: open the URL kfstudio printed (it ends in ?token=...)"
        if not hmac.compare_digest(given.encode(), self.token.encode()):
            return "wrong access token: open the URL kfstudio printed for this run"
        return None

    def _origin_allowed(self, origin: str, host_name: str, port: int) -> bool:
        try:
            parts = urlsplit(origin)
            origin_port = parts.port
        except ValueError:
            return False
        if parts.scheme not in ("http", "https") or parts.hostname is None:
            return False
        if (origin_port or (443 if parts.scheme == "https" else 80)) != port:
            return False
        name = parts.hostname.lower()
        if self.host in WILDCARDS:  # any host may be named: the page must be the studio's own
            return name == host_name
        return self._host_allowed(name)


def _all(headers, name: str) -> list[str]:
    if hasattr(headers, "get_all"):  # websockets' Headers: a header may come more than once
        return list(headers.get_all(name))
    value = headers.get(name)
    return [] if value is None else [value]


def _host_name(host: str) -> str | None:
    """The name in a Host header (``[::1]:8080`` -> ``::1``), None if malformed."""
    try:
        name = urlsplit(f"//{host}").hostname
    except ValueError:
        return None
    return name.lower() if name else None


def _query_token(path: str) -> str | None:
    values = parse_qs(urlsplit(path).query).get("token")
    return values[0] if values else None


def _cookie(headers, name: str) -> str | None:
    for line in _all(headers, "Cookie"):
        for part in line.split(";"):
            key, _, value = part.strip().partition("=")
            if key == name:
                return value
    return None


def _gate(access: Access, inner, installed: list):
    """A ``process_request`` for websockets' server: refuse, else pass on to viser's."""
    installed.append(True)

    def process_request(connection, request):
        port = connection.local_address[1]
        reason = access.refusal(request.headers, request.path, port)
        if reason is not None:
            response = connection.respond(http.HTTPStatus.FORBIDDEN,
                                          f"kfstudio studio: refused: {reason}\n")
            response.headers["Content-Type"] = "text/plain; charset=utf-8"
            return response
        response = inner(connection, request) if inner is not None else None
        if response is not None and access.token and _query_token(request.path):
            response.headers["Set-Cookie"] = (f"{access.cookie_name(port)}={access.token}; "
                                              "Path=/; HttpOnly; SameSite=Strict")
        return response

    return process_request


def open_server(access: Access, port: int):
    """A ``viser.ViserServer`` on ``access.host``:``port`` whose every request passes
    ``access``; raises RuntimeError rather than serve without the check."""
    import viser
    import websockets.asyncio.server as ws_server

    installed: list = []
    original = ws_server.serve

    def serve(handler, *args, process_request=None, **kwargs):
        return original(handler, *args, process_request=_gate(access, process_request,
                                                              installed), **kwargs)

    with _PATCH:  # the swap lasts only while viser binds its socket (its start waits for it)
        ws_server.serve = serve
        try:
            server = viser.ViserServer(host=access.host, port=port, verbose=False)
        finally:
            ws_server.serve = original
    if not installed:
        server.stop()
        raise RuntimeError("the studio's access check could not be installed in this viser "
                           "version; refusing to serve (pin viser==1.1.1)")
    check_inputs(server)
    return server


def check_inputs(server) -> None:
    """Drop GUI updates that set what the server did not offer (see the module's note)."""
    from viser import _messages

    def check(client_id, message) -> None:
        handle = server.gui._gui_input_handle_from_uuid.get(message.uuid)
        if handle is None:
            return
        value = message.updates.get("value")
        message.updates.clear()  # only the value is the client's to set, and only if offered
        if value is not None and offered(handle._impl, value):
            message.updates["value"] = value
        elif handle._impl.is_button:
            # viser calls a button's callbacks even with no update: point the message at no
            # input, so viser's handler after this one finds none and drops it
            message.uuid = ""

    # viser awaits its handlers in order, each with this message: this one runs first
    server._websock_server._incoming_handlers.setdefault(
        _messages.GuiUpdateMessage, []).insert(0, check)


def offered(state, value) -> bool:
    """Whether ``value`` is one the input ``state`` (viser's handle state) offers now."""
    props = state.props
    if getattr(props, "disabled", False) or getattr(props, "visible", True) is False:
        return False
    current = state.value
    if hasattr(props, "options"):  # dropdowns and button groups (a button group is a button)
        return isinstance(value, str) and value in props.options
    if state.is_button:
        return value is True
    if isinstance(current, bool):
        return isinstance(value, bool)
    if isinstance(current, str):
        return isinstance(value, str) and len(value) <= MAX_TEXT
    if isinstance(current, (int, float)):
        return _number_in(value, getattr(props, "min", None), getattr(props, "max", None))
    if isinstance(current, tuple):
        if not isinstance(value, (list, tuple)) or len(value) != len(current):
            return False
        lo, hi = getattr(props, "min", None), getattr(props, "max", None)
        def pick(b, i):
            return (b[i] if isinstance(b, (list, tuple)) else b)
        return all(_number_in(v, pick(lo, i), pick(hi, i)) for i, v in enumerate(value))
    return False


def _number_in(value, lo, hi) -> bool:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return False
    return (lo is None or value >= lo) and (hi is None or value <= hi)
