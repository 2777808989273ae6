"""The console's web server: the page's files over HTTP and one WebSocket per page, on an
asyncio loop in a thread of its own (rclpy on Jazzy has no asyncio executor).

No ROS here. The owner gives three callables: ``state()`` (a JSON-able dict, sent to every page
at ``state_rate_hz``, newest wins), ``resource(path)`` (``(body, content type)`` for a path the
page's files do not cover, such as the latest camera frame, or None: 404) and
``command(dict) -> dict`` (run in a worker thread: it may block on the graph). Bound to
127.0.0.1 unless told otherwise; any other address needs an access token, asked of every HTTP
request and of the WebSocket handshake (``?token=`` or an ``Authorization: Bearer`` header).
"""

from __future__ import annotations

import asyncio
import hmac
import ipaddress
import json
import mimetypes
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from http import HTTPStatus
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

STATIC_DIR = Path(__file__).with_name("static")
MAX_COMMAND_BYTES = 64 * 1024  # a command is a few fields; anything bigger is not one


@dataclass(frozen=True)
class ServerConfig:
    host: str = "127.0.0.1"
    port: int = 8080  # 0: any free port (tests)
    token: str = ""
    state_rate_hz: float = 5.0

    def validate(self) -> None:
        if not self.token and not is_loopback(self.host):
            raise ValueError(
                f"host {self.host!r} is reachable from other machines: set the access token parameter "
                "'token' (or bind 127.0.0.1 and reach it through an SSH tunnel)"
            )
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be 0..65535, got {self.port}")
        if not 0.2 <= self.state_rate_hz <= 30.0:
            raise ValueError(f"state_rate_hz must be 0.2..30, got {self.state_rate_hz}")


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _response(status: HTTPStatus, body: bytes, content_type: str) -> Response:
    headers = Headers()
    headers["Content-Type"] = content_type
    headers["Content-Length"] = str(len(body))
    headers["Cache-Control"] = "no-store"
    return Response(status.value, status.phrase, headers, body)


class ConsoleServer:
    def __init__(
        self,
        config: ServerConfig,
        state: Callable[[], dict],
        resource: Callable[[str], tuple[bytes, str] | None],
        command: Callable[[dict], dict],
        log: Callable[[str], None] = print,
    ) -> None:
        config.validate()
        self.config = config
        self._state = state
        self._resource = resource
        self._command = command
        self._log = log
        self._workers = ThreadPoolExecutor(4, thread_name_prefix="console-command")
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: Server | None = None
        self._started = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="console-web", daemon=True)
        self.port = 0
        self.pages = 0  # open WebSockets

    # -- lifecycle ------------------------------------------------------------------------
    def start(self, timeout_s: float = 10.0) -> ConsoleServer:
        self._thread.start()
        if not self._started.wait(timeout_s):
            raise RuntimeError("the console's web server did not start")
        if self._error is not None:  # a port in use, an address not of this machine: the node cannot start
            raise ValueError(f"cannot listen on {self.config.host}:{self.config.port}: {self._error}")
        return self

    def stop(self) -> None:
        if self._loop is not None and self._server is not None:
            self._loop.call_soon_threadsafe(self._server.close)
        self._thread.join(5.0)
        self._workers.shutdown(wait=False, cancel_futures=True)

    def _run(self) -> None:
        asyncio.run(self._main())

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        try:
            self._server = await serve(
                self._socket,
                self.config.host,
                self.config.port,
                process_request=self._http,
                max_size=MAX_COMMAND_BYTES,
            )
        except OSError as exc:
            self._error = exc
            self._started.set()
            return
        self.port = self._server.sockets[0].getsockname()[1]
        self._started.set()
        await self._server.wait_closed()

    # -- HTTP -----------------------------------------------------------------------------
    def _authorised(self, request: Request) -> bool:
        if not self.config.token:
            return True
        query = parse_qs(urlsplit(request.path).query)
        given = query.get("token", [""])[0]
        bearer = request.headers.get("Authorization", "")
        if bearer.startswith("Bearer "):
            given = given or bearer[len("Bearer ") :]
        return hmac.compare_digest(given.encode(), self.config.token.encode())

    def _http(self, connection: ServerConnection, request: Request) -> Response | None:
        if not self._authorised(request):
            return _response(HTTPStatus.UNAUTHORIZED, b"access token missing or wrong\n", "text/plain")
        path = urlsplit(request.path).path
        if path == "/ws":
            origin = request.headers.get("Origin")
            host = request.headers.get("Host", "")
            if origin is not None and urlsplit(origin).netloc != host:  # another site's page
                return _response(HTTPStatus.FORBIDDEN, b"cross-origin WebSocket refused\n", "text/plain")
            return None  # the WebSocket handshake goes on
        name = "index.html" if path in ("/", "/index.html") else path.lstrip("/")
        file = (STATIC_DIR / name).resolve()
        if STATIC_DIR.resolve() not in file.parents or not file.is_file():
            found = self._resource(path)
            if found is None:
                return _response(HTTPStatus.NOT_FOUND, f"{path}: not there (yet)\n".encode(), "text/plain")
            return _response(HTTPStatus.OK, *found)
        kind = mimetypes.guess_type(file.name)[0] or "application/octet-stream"
        return _response(HTTPStatus.OK, file.read_bytes(), kind)

    # -- WebSocket ------------------------------------------------------------------------
    async def _socket(self, connection: ServerConnection) -> None:
        self.pages += 1
        sender = asyncio.create_task(self._send_state(connection))
        try:
            async for raw in connection:
                reply = await self._handle(raw)
                await connection.send(json.dumps(reply))
        except ConnectionClosed:
            pass
        finally:
            sender.cancel()
            self.pages -= 1

    async def _handle(self, raw: str | bytes) -> dict:
        try:
            message = json.loads(raw)
            if not isinstance(message, dict) or not isinstance(message.get("cmd"), str):
                raise ValueError("a command is a JSON object with a string 'cmd'")
        except ValueError as exc:
            return {"type": "reply", "id": None, "success": False, "message": f"bad command: {exc}"}
        loop = asyncio.get_running_loop()
        try:
            answer = await loop.run_in_executor(self._workers, self._command, message)
        except Exception as exc:  # the page shows it; the node keeps running
            self._log(f"console command {message.get('cmd')!r} failed: {exc!r}")
            answer = {"success": False, "message": f"{message.get('cmd')}: {exc}"}
        return {"type": "reply", "id": message.get("id"), "cmd": message["cmd"], **answer}

    async def _send_state(self, connection: ServerConnection) -> None:
        period_s = 1.0 / self.config.state_rate_hz
        try:
            while True:
                started = time.monotonic()
                await connection.send(json.dumps({"type": "state", **self._state()}))
                await asyncio.sleep(max(0.0, period_s - (time.monotonic() - started)))
        except ConnectionClosed:
            pass
