"""The explorer's HTTP server: standard-library ``ThreadingHTTPServer`` on 127.0.0.1 only.

Routes (JSON unless noted; docs/explorer.md lists them with examples):

=======  ==========================  =====================================================
GET      ``/``, ``/explore.js``,     the page (HTML, JS, CSS; no build step, no network)
         ``/explore.css``
GET      ``/api/map``                raster, walls, states, candidate sites (static)
GET      ``/api/state``              layout, per-state ``U_n``, average, minimum, undo/redo
GET      ``/api/version``            layout version (other pages poll it)
GET      ``/api/confusions?state=I`` ``U_n`` of state ``I`` and the states it is confused with
GET      ``/api/mount?site=S``       mount point, stripe and wall ends of a landmark at site ``S``
GET      ``/api/reflector?cell=C``   reflector layer: what the worst place of cell ``C`` sees, why
POST     ``/api/landmarks``          ``{"site": S}``: add a landmark
DELETE   ``/api/landmarks/S``        remove the landmark at site ``S``
POST     ``/api/undo``, ``/api/redo``
POST     ``/api/suggest``            one exact greedy step: the best five candidates
                                     (``{"objective": "coverage"}``: the coverage rule's)
POST     ``/api/auto``               start greedy to the stop rule; GET: its progress
                                     (``{"objective": "coverage"}``: the coverage greedy)
POST     ``/api/auto/stop``          stop Auto after its current pick
POST     ``/api/export``             write landmarks.yaml/.csv into the export folder
=======  ==========================  =====================================================

A bad request gets a 4xx status and one line of JSON ``{"error": "..."}``: unknown path (404),
wrong method (405), a foreign ``Host`` header (403, against DNS rebinding), a chunked body
(411: send ``Content-Length``; a body without either is empty, as HTTP/1.1 says), larger than
:data:`MAX_BODY_BYTES` (413), not JSON (415/400), JSON nested deeper than
:data:`MAX_JSON_DEPTH` (400), invalid values (400), an export the folder refuses (403 for
permissions, 422 otherwise), Auto running (409). The server never dies of a request; a client
that disconnects is dropped quietly, and a connection idle for :data:`CONNECTION_TIMEOUT_S`
is closed (a socket cannot hold a thread for ever).
"""

from __future__ import annotations

import json
import re
import sys
import traceback
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

from lmplace.errors import InputError, LmplaceError
from lmplace.explore.state import BusyError, ExplorerState

__all__ = ["CONNECTION_TIMEOUT_S", "MAX_BODY_BYTES", "MAX_JSON_DEPTH", "ExplorerServer",
           "make_server"]

#: Largest request body accepted (bytes); the page never sends more than a few dozen.
MAX_BODY_BYTES = 16 * 1024
#: Deepest nesting of arrays and objects a JSON body may have (the page sends depth 1).
MAX_JSON_DEPTH = 32
#: Seconds a connection may stay silent (between or inside requests) before it is closed.
CONNECTION_TIMEOUT_S = 30.0
HOST = "127.0.0.1"

_STATIC = {"/": ("index.html", "text/html; charset=utf-8"),
           "/index.html": ("index.html", "text/html; charset=utf-8"),
           "/explore.js": ("explore.js", "text/javascript; charset=utf-8"),
           "/explore.css": ("explore.css", "text/css; charset=utf-8")}
_LANDMARK = re.compile(r"^/api/landmarks/(-?\d{1,12})$")


class _HTTPError(Exception):
    def __init__(self, status: int, message: str, headers: dict | None = None):
        super().__init__(message)
        self.status = status
        self.headers = headers or {}


def _json_depth(raw: str) -> int:
    """Deepest nesting of ``[``/``{`` outside strings, counted before parsing (a body nested
    10,000 deep would exhaust the parser's recursion)."""
    depth = deepest = 0
    in_string = escaped = False
    for ch in raw:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


def _static(name: str) -> bytes:
    return (resources.files("lmplace.explore") / "static" / name).read_bytes()


class _Handler(BaseHTTPRequestHandler):
    server: ExplorerServer
    protocol_version = "HTTP/1.1"
    server_version = "lmplace-explore"
    sys_version = ""

    # -- plumbing -------------------------------------------------------------------------
    def setup(self):
        self.timeout = self.server.connection_timeout_s  # socket timeout of this connection
        super().setup()

    def log_message(self, format, *args):  # noqa: A002 - the base class's name
        if self.server.verbose:
            sys.stderr.write(f"explore: {self.address_string()} {format % args}\n")

    def _send(self, status: int, body: bytes, content_type: str, headers=None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        for k, v in (headers or {}).items():
            self.send_header(k, v)
        if self.close_connection:
            self.send_header("Connection", "close")
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: int, payload, headers=None) -> None:
        body = json.dumps(payload, allow_nan=False, separators=(",", ":")).encode()
        self._send(status, body, "application/json", headers)

    def _error(self, status: int, message: str, headers=None) -> None:
        line = " ".join(str(message).split())  # one line
        self._json(status, {"error": line}, headers)

    def _check_host(self) -> None:
        port = self.server.server_address[1]
        host = (self.headers.get("Host") or "").strip().lower()
        if host not in {f"127.0.0.1:{port}", f"localhost:{port}"}:
            raise _HTTPError(HTTPStatus.FORBIDDEN,
                             f"unexpected Host header {host!r}: the explorer answers only "
                             f"127.0.0.1:{port}")

    def _body(self) -> dict:
        """The request's JSON object (``{}`` for an empty body), size-checked first."""
        if "chunked" in (self.headers.get("Transfer-Encoding") or "").lower():
            self.close_connection = True
            raise _HTTPError(HTTPStatus.LENGTH_REQUIRED,
                             "chunked bodies are not accepted; send Content-Length")
        raw_length = self.headers.get("Content-Length")
        if raw_length is None:
            return {}
        try:
            length = int(raw_length)
        except ValueError:
            self.close_connection = True
            raise _HTTPError(HTTPStatus.BAD_REQUEST,
                             f"expected a whole number Content-Length, got {raw_length!r}"
                             ) from None
        if length < 0:
            self.close_connection = True
            raise _HTTPError(HTTPStatus.BAD_REQUEST, "expected Content-Length >= 0")
        if length > MAX_BODY_BYTES:
            self.close_connection = True  # the body is not read
            raise _HTTPError(HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
                             f"request body of {length} bytes is larger than the limit of "
                             f"{MAX_BODY_BYTES} bytes")
        raw = self.rfile.read(length) if length else b""
        if not raw.strip():
            return {}
        ctype = (self.headers.get("Content-Type") or "").split(";")[0].strip().lower()
        if ctype != "application/json":
            raise _HTTPError(HTTPStatus.UNSUPPORTED_MEDIA_TYPE,
                             f"expected Content-Type application/json, got {ctype or 'none'!r}")
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise _HTTPError(HTTPStatus.BAD_REQUEST, f"malformed JSON body: {exc}") from None
        if _json_depth(text) > MAX_JSON_DEPTH:
            raise _HTTPError(HTTPStatus.BAD_REQUEST, f"JSON body nested deeper than "
                             f"{MAX_JSON_DEPTH} levels")
        try:
            doc = json.loads(text)
        except (json.JSONDecodeError, RecursionError) as exc:
            raise _HTTPError(HTTPStatus.BAD_REQUEST,
                             f"malformed JSON body: {str(exc)[:120]}") from None
        except ValueError as exc:  # e.g. an integer of more than 4300 digits
            raise _HTTPError(HTTPStatus.BAD_REQUEST,
                             f"bad value in the JSON body: {str(exc)[:120]}") from None
        if not isinstance(doc, dict):
            raise _HTTPError(HTTPStatus.BAD_REQUEST,
                             f"expected a JSON object, got {type(doc).__name__}")
        return doc

    # -- dispatch -------------------------------------------------------------------------
    def _route(self, method: str):
        """``(handler, allowed_methods)`` for the request path."""
        path = urlsplit(self.path).path
        st: ExplorerState = self.server.state
        if path in _STATIC:
            name, ctype = _STATIC[path]
            return {"GET": lambda: self._send(200, _static(name), ctype)}
        if path == "/favicon.ico":
            return {"GET": lambda: self._send(204, b"", "image/x-icon")}
        m = _LANDMARK.match(path)
        if m:
            return {"DELETE": lambda: self._json(200, st.remove(int(m.group(1))))}
        body = self._body if method == "POST" else dict
        routes = {
            "/api/map": {"GET": lambda: self._json(200, st.map_payload())},
            "/api/state": {"GET": lambda: self._json(200, st.snapshot())},
            "/api/version": {"GET": lambda: self._json(200, {"version": st.version,
                                                             "auto": st.auto_status()})},
            "/api/confusions": {"GET": lambda: self._json(200, st.confusions(
                self._query_int("state")))},
            "/api/mount": {"GET": lambda: self._json(200, st.mount(self._query_int("site")))},
            "/api/reflector": {"GET": lambda: self._json(200, st.reflector_place(
                self._query_int("cell")))},
            "/api/landmarks": {"POST": lambda: self._json(200, st.add(
                self._field(body(), "site")))},
            "/api/undo": {"POST": lambda: (body(), self._json(200, st.undo()))},
            "/api/redo": {"POST": lambda: (body(), self._json(200, st.redo()))},
            "/api/suggest": {"POST": lambda: self._json(200, st.suggest(
                objective=body().get("objective")))},
            "/api/auto": {"GET": lambda: self._json(200, st.auto_status()),
                          "POST": lambda: self._json(202, st.start_auto(
                              objective=body().get("objective")))},
            "/api/auto/stop": {"POST": lambda: (body(), self._json(200, st.stop_auto()))},
            "/api/export": {"POST": lambda: (body(), self._json(200, self._export()))},
        }
        if path not in routes:
            raise _HTTPError(HTTPStatus.NOT_FOUND, f"no such path {path!r}")
        return routes[path]

    def _export(self):
        """Export into the server's folder; a folder that refuses the files is the user's
        error (4xx naming it), not the server's."""
        try:
            return self.server.state.export(self.server.out_dir)
        except PermissionError as exc:
            raise _HTTPError(HTTPStatus.FORBIDDEN, f"cannot write into the export folder "
                             f"{self.server.out_dir}: {exc.strerror or 'permission denied'} "
                             "(make it writable, or restart with another --out)") from None
        except OSError as exc:
            raise _HTTPError(HTTPStatus.UNPROCESSABLE_ENTITY, f"cannot write into the export "
                             f"folder {self.server.out_dir}: {exc.strerror or exc}") from None

    def _query_int(self, name: str) -> int:
        values = parse_qs(urlsplit(self.path).query).get(name)
        if not values or len(values) != 1:
            raise InputError(f"expected one query parameter {name}=<integer>", field=name)
        try:
            return int(values[0])
        except ValueError:
            raise InputError(f"expected an integer, got {values[0]!r}", field=name) from None

    @staticmethod
    def _field(doc: dict, name: str):
        if name not in doc:
            raise InputError(f"expected a JSON object with key {name!r}", field=name)
        return doc[name]

    def _dispatch(self, method: str) -> None:
        try:
            if method != "POST" and (self.headers.get("Content-Length", "0") not in ("", "0")
                                     or self.headers.get("Transfer-Encoding")):
                self.close_connection = True  # a body we do not read: do not reuse the socket
            self._check_host()
            handlers = self._route(method)
            if method not in handlers:
                allowed = ", ".join(sorted(handlers))
                if method == "POST":
                    self.close_connection = True  # an unread body may follow
                raise _HTTPError(HTTPStatus.METHOD_NOT_ALLOWED,
                                 f"method {method} is not allowed on {urlsplit(self.path).path}"
                                 f" (allowed: {allowed})", {"Allow": allowed})
            handlers[method]()
        except _HTTPError as exc:
            self._error(exc.status, str(exc), exc.headers)
        except BusyError as exc:
            self._error(HTTPStatus.CONFLICT, str(exc))
        except InputError as exc:
            self._error(HTTPStatus.BAD_REQUEST, str(exc))
        except LmplaceError as exc:
            self._error(HTTPStatus.UNPROCESSABLE_ENTITY, str(exc))
        except (ConnectionError, TimeoutError):  # the client went away: nothing to answer
            self.close_connection = True
        except Exception as exc:  # a bug: report it, keep serving
            traceback.print_exc(file=sys.stderr)
            self.close_connection = True
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR,
                        f"internal error: {type(exc).__name__}: {exc}")

    def do_GET(self):  # noqa: N802 - http.server's naming
        self._dispatch("GET")

    def do_POST(self):  # noqa: N802
        self._dispatch("POST")

    def do_DELETE(self):  # noqa: N802
        self._dispatch("DELETE")

    def do_PUT(self):  # noqa: N802
        self._dispatch("PUT")

    def do_PATCH(self):  # noqa: N802
        self._dispatch("PATCH")

    def do_HEAD(self):  # noqa: N802
        self._dispatch("HEAD")

    def do_OPTIONS(self):  # noqa: N802
        self._dispatch("OPTIONS")

    def send_error(self, code, message=None, explain=None):
        """Errors raised by http.server itself (bad request line, header too long): JSON."""
        self.close_connection = True
        if self.request_version == "HTTP/0.9":  # unparsed request line: answer with a status
            self.request_version = "HTTP/1.0"
        try:
            self._error(code, message or HTTPStatus(code).phrase)
        except Exception:  # the connection is gone
            pass


class ExplorerServer(ThreadingHTTPServer):
    """The explorer's server: ``state`` shared by every request, exports into ``out_dir``.

    ``state`` may be set after binding (the CLI binds first, so that a busy port fails before
    the engine is built); requests are served only from :meth:`serve_forever` on.

    Attributes
    ----------
    url : str
        ``http://127.0.0.1:PORT/``.
    """

    daemon_threads = True
    allow_reuse_address = False

    def __init__(self, state: ExplorerState | None, out_dir: Path | str, *, port: int = 0,
                 verbose: bool = False, connection_timeout_s: float = CONNECTION_TIMEOUT_S):
        self.state = state
        self.out_dir = Path(out_dir)
        self.verbose = verbose
        self.connection_timeout_s = float(connection_timeout_s)
        super().__init__((HOST, port), _Handler)

    def handle_error(self, request, client_address) -> None:
        """A client that disconnects or times out is dropped quietly (socketserver would print
        a traceback per request); anything else is one line on stderr."""
        exc = sys.exc_info()[1]
        if isinstance(exc, (ConnectionError, TimeoutError)):
            return
        sys.stderr.write(f"explore: error serving {client_address[0]}: "
                         f"{type(exc).__name__}: {' '.join(str(exc).split())[:200]}\n")

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.server_address[1]}/"

    def server_close(self) -> None:
        if self.state is not None:
            self.state.stop_auto()
            self.state.wait_auto(timeout=30.0)
        super().server_close()


def make_server(state: ExplorerState | None, out_dir: Path | str, *, port: int = 0,
                verbose: bool = False,
                connection_timeout_s: float = CONNECTION_TIMEOUT_S) -> ExplorerServer:
    """An :class:`ExplorerServer` bound to 127.0.0.1:``port`` (0: any free port).

    Raises
    ------
    InputError
        A port outside 0..65535, or one already in use.
    """
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise InputError(f"expected a port number in 0..65535, got {port!r}", field="port")
    try:
        return ExplorerServer(state, out_dir, port=port, verbose=verbose,
                              connection_timeout_s=connection_timeout_s)
    except OSError as exc:
        raise InputError(f"cannot listen on {HOST}:{port} ({exc.strerror or exc}); choose "
                         "another port with --port, or 0 for any free one",
                         field="port") from None
