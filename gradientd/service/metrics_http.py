"""/metrics over HTTP/1.0 from one thread of its own (MetricsServer), for the daemon's registry."""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import math
import selectors
import socket
import threading
import time

from prometheus_client import CollectorRegistry
from prometheus_client.exposition import choose_encoder

log = logging.getLogger(__name__)


class _Connection:
    """One client of the metrics server: its socket, what it sent, what it is owed."""

    __slots__ = ("deadline", "inbox", "outbox", "sock")

    def __init__(self, sock: socket.socket, deadline: float) -> None:
        self.sock = sock
        self.deadline = deadline
        self.inbox = b""
        self.outbox: memoryview | None = None  # the response, once the request is complete


class MetricsServer:
    """/metrics over HTTP/1.0 from ONE thread that multiplexes every connection.

    A thread per connection (prometheus-client's server) let 14 slow clients under a task
    limit make 9 of 10 scrapes fail, with a traceback per failed thread start. Here the
    thread is started once, at `start()`; sockets are non-blocking and watched with a
    selector, so a slow client holds a connection slot, never the thread. At most
    `MAX_CONNECTIONS` are open (a new one evicts the oldest, so a flood of idle
    connections cannot lock a scraper out), a request must arrive complete within
    `REQUEST_TIMEOUT_S` and be at most `MAX_REQUEST_BYTES`, the answer must be taken
    within `RESPONSE_TIMEOUT_S`. Errors are logged at most once per `LOG_INTERVAL_S`.
    `stop()` returns within ~0.1 s.
    """

    MAX_CONNECTIONS = 32
    MAX_REQUEST_BYTES = 8192
    REQUEST_TIMEOUT_S = 5.0
    RESPONSE_TIMEOUT_S = 10.0
    LOG_INTERVAL_S = 10.0

    def __init__(self, registry: CollectorRegistry, address: str, port: int) -> None:
        self.registry = registry
        self.address = address
        self.port = port
        self.served = 0  # responses completed (any status)
        self.evicted = 0  # connections closed to make room, or timed out
        self._listener: socket.socket | None = None
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self._last_log: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def start(self) -> int:
        """Bind and serve; returns the bound port (useful with port 0). OSError if it cannot."""
        family = (
            socket.AF_INET6 if ipaddress.ip_address(self.address).version == 6 else socket.AF_INET
        )
        listener = socket.socket(family, socket.SOCK_STREAM)
        try:
            listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            listener.bind((self.address, self.port))
            listener.listen(64)
            listener.setblocking(False)
            self._wake_r, self._wake_w = socket.socketpair()
            self._wake_r.setblocking(False)
            self._wake_w.setblocking(False)
            self._thread = threading.Thread(
                target=self._main, args=(listener,), name="gradientd-metrics", daemon=True
            )
            self._thread.start()
        except BaseException:
            listener.close()
            for s in (self._wake_r, self._wake_w):
                if s is not None:
                    s.close()
            self._wake_r = self._wake_w = None
            raise
        self._listener = listener
        self.port = listener.getsockname()[1]
        return self.port

    @property
    def url(self) -> str:
        host = f"[{self.address}]" if ":" in self.address else self.address
        return f"http://{host}:{self.port}/metrics"

    def stop(self) -> None:
        if self._listener is None:
            return
        self._stopping.set()
        if self._wake_w is not None:
            with contextlib.suppress(OSError):
                self._wake_w.send(b"x")
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        for s in (self._listener, self._wake_r, self._wake_w):
            if s is not None:
                s.close()
        self._listener = self._wake_r = self._wake_w = None
        self._thread = None

    # -- the serving thread ----------------------------------------------------------------
    def _log(self, kind: str, msg: str, *args: object) -> None:
        now = time.monotonic()
        if now - self._last_log.get(kind, -math.inf) < self.LOG_INTERVAL_S:
            self._suppressed[kind] = self._suppressed.get(kind, 0) + 1
            return
        self._last_log[kind] = now
        n = self._suppressed.pop(kind, 0)
        log.warning("metrics server: " + msg + (f" ({n} more since)" if n else ""), *args)

    def _main(self, listener: socket.socket) -> None:
        sel = selectors.DefaultSelector()
        conns: dict[int, _Connection] = {}
        assert self._wake_r is not None
        sel.register(listener, selectors.EVENT_READ, None)
        sel.register(self._wake_r, selectors.EVENT_READ, None)
        try:
            while not self._stopping.is_set():
                try:
                    events = sel.select(timeout=0.5)
                except OSError as exc:  # pragma: no cover - EINTR is retried by Python
                    self._log("select", "select failed: %s", exc)
                    time.sleep(0.1)
                    continue
                now = time.monotonic()
                for key, mask in events:
                    sock = key.fileobj
                    if sock is listener:
                        self._accept(listener, sel, conns, now)
                    elif sock is self._wake_r:
                        with contextlib.suppress(OSError):
                            self._wake_r.recv(64)
                    else:
                        conn = conns.get(key.fd)
                        if conn is not None:
                            self._serve(conn, mask, sel, conns)
                for fd, conn in list(conns.items()):
                    if now > conn.deadline:
                        self.evicted += 1
                        self._close(fd, sel, conns)
        except Exception as exc:  # never let the thread die silently
            log.error("metrics server stopped: %s: %s", type(exc).__name__, exc)
        finally:
            for fd in list(conns):
                self._close(fd, sel, conns)
            sel.close()

    def _accept(
        self, listener: socket.socket, sel: selectors.BaseSelector, conns: dict, now: float
    ) -> None:
        for _ in range(64):  # all pending, bounded per wake-up
            try:
                sock, _addr = listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # EMFILE, ENFILE, ENOBUFS: the backlog keeps them
                self._log("accept", "cannot accept a connection: %s", exc.strerror or exc)
                return
            sock.setblocking(False)
            if len(conns) >= self.MAX_CONNECTIONS:  # evict the oldest: newcomers get served
                oldest = min(conns, key=lambda fd: conns[fd].deadline)
                self.evicted += 1
                self._close(oldest, sel, conns)
            conn = _Connection(sock, now + self.REQUEST_TIMEOUT_S)
            conns[sock.fileno()] = conn
            sel.register(sock, selectors.EVENT_READ, None)

    def _close(self, fd: int, sel: selectors.BaseSelector, conns: dict) -> None:
        conn = conns.pop(fd, None)
        if conn is None:
            return
        with contextlib.suppress(KeyError, ValueError, OSError):
            sel.unregister(conn.sock)
        with contextlib.suppress(OSError):
            conn.sock.close()

    def _serve(
        self, conn: _Connection, mask: int, sel: selectors.BaseSelector, conns: dict
    ) -> None:
        fd = conn.sock.fileno()
        try:
            if conn.outbox is None and mask & selectors.EVENT_READ:
                data = conn.sock.recv(4096)
                if not data:
                    self._close(fd, sel, conns)
                    return
                conn.inbox += data
                end = conn.inbox.find(b"\r\n\r\n")
                if end < 0:
                    end = conn.inbox.find(b"\n\n")
                if end < 0:
                    if len(conn.inbox) > self.MAX_REQUEST_BYTES:
                        conn.outbox = memoryview(_response(431, b"request too large\n"))
                    else:
                        return
                else:
                    conn.outbox = memoryview(self._respond(conn.inbox[:end]))
                conn.inbox = b""
                conn.deadline = time.monotonic() + self.RESPONSE_TIMEOUT_S
                sel.modify(conn.sock, selectors.EVENT_WRITE, None)
            if conn.outbox is not None:
                sent = conn.sock.send(conn.outbox)
                conn.outbox = conn.outbox[sent:]
                if not len(conn.outbox):
                    self.served += 1
                    self._close(fd, sel, conns)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:  # reset by the peer, broken pipe: its problem, not ours
            self._close(fd, sel, conns)

    def _respond(self, head: bytes) -> bytes:
        lines = head.decode("latin-1", "replace").splitlines()
        parts = lines[0].split() if lines else []
        if len(parts) < 2:
            return _response(400, b"bad request\n")
        method, target = parts[0], parts[1]
        path = target.split("?", 1)[0]
        if method not in ("GET", "HEAD"):
            return _response(405, b"use GET\n", [("Allow", "GET, HEAD")])
        if path not in ("/metrics", "/"):
            return _response(404, b"not found: metrics are at /metrics\n")
        accept = ""
        for line in lines[1:]:
            name, _, value = line.partition(":")
            if name.strip().lower() == "accept":
                accept = value.strip()
        try:
            encoder, content_type = choose_encoder(accept)
            body = encoder(self.registry)
        except Exception as exc:  # a collector failed: answer 500, log (rate limited)
            self._log("render", "scrape failed: %s: %s", type(exc).__name__, exc)
            return _response(500, b"scrape failed\n")
        return _response(200, body, [("Content-Type", content_type)], head_only=method == "HEAD")


_REASONS = {
    200: "OK",
    400: "Bad Request",
    404: "Not Found",
    405: "Method Not Allowed",
    431: "Request Header Fields Too Large",
    500: "Internal Server Error",
}


def _response(
    status: int,
    body: bytes,
    headers: list[tuple[str, str]] | None = None,
    head_only: bool = False,
) -> bytes:
    fields = [("Content-Length", str(len(body))), ("Connection", "close"), *(headers or [])]
    if not any(k == "Content-Type" for k, _ in fields):
        fields.append(("Content-Type", "text/plain; charset=utf-8"))
    head = f"HTTP/1.0 {status} {_REASONS.get(status, 'Error')}\r\n" + "".join(
        f"{k}: {v}\r\n" for k, v in fields
    )
    return (head + "\r\n").encode("latin-1") + (b"" if head_only else body)
