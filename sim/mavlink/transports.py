"""Thin asyncio transports for the simulator's links: bytes to and from the sans-I/O endpoint.

Connection URLs, as MAVProxy and pymavlink users write them:

``udpout:HOST:PORT``  send to a ground station listening there (SITL's 14550); its replies come
                      back to our source port
``udpin:HOST:PORT``   listen there; answer whoever sent the last datagram (also ``udp:``), except
                      one ``on_data`` refused (returned False: with signing on, a datagram
                      whose messages were all refused does not take the link over)
``tcpin:HOST:PORT``   a TCP server (SITL's 5760); one client at a time, a new client replaces the
                      old one (the link's state is reset)
``tcp:HOST:PORT``     connect to a TCP server (retrying every second)
``pty``               a pseudo-terminal pair in raw mode, for serial-port clients; the slave's
                      path (``/dev/pts/N``) is what :meth:`Transport.describe` reports

Every transport calls ``on_data(bytes)`` for what arrives (whole datagrams for UDP) and
``on_reset()`` when a new peer replaces the old one, and sends with :meth:`Transport.send`.
Nothing here parses MAVLink.
"""

from __future__ import annotations

import asyncio
import logging
import os
import socket
import termios
import tty
from typing import Callable

from flowpilot.endpoints import Endpoint
from flowpilot.endpoints import parse_url as _parse_url

log = logging.getLogger(__name__)

OnData = Callable[[bytes], "bool | None"]  # False: nothing in it was taken
OnReset = Callable[[], None]


# The URLs are parsed by the one parser the companion uses too: one syntax, one function (serial
# devices are the companion's only; the simulator offers a pty instead).
LinkUrl = Endpoint


def parse_url(text: str) -> Endpoint:
    """A link URL for the simulator (see :func:`flowpilot.endpoints.parse_url`); ValueError otherwise."""
    url = _parse_url(text)
    if url.kind == "serial":
        raise ValueError(f"link URL {text!r}: the simulator offers a serial link as 'pty', not a device")
    return url


class Transport:
    """Base: ``start`` opens it, ``send`` writes chunks, ``close`` ends it, ``describe`` says
    where it is."""

    def __init__(self, url: LinkUrl, on_data: OnData, on_reset: OnReset) -> None:
        self.url = url
        self._on_data = on_data
        self._on_reset = on_reset

    async def start(self) -> None:
        raise NotImplementedError

    def send(self, chunks: list[bytes]) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def describe(self) -> str:
        return self.url.text


class _Datagram(asyncio.DatagramProtocol):
    def __init__(self, owner: "UdpTransport") -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr) -> None:
        self.owner._received(data, addr)

    def error_received(self, exc: Exception) -> None:  # e.g. ICMP port unreachable on udpout
        log.debug("udp %s: %s", self.owner.url.text, exc)


class UdpTransport(Transport):
    """udpout (fixed remote) and udpin (remote = last sender)."""

    def __init__(self, url: LinkUrl, on_data: OnData, on_reset: OnReset) -> None:
        super().__init__(url, on_data, on_reset)
        self._t: asyncio.DatagramTransport | None = None
        self._remote = (url.host, url.port) if url.kind == "udpout" else None
        self._local = ""

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        if self.url.kind == "udpout":
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind(("0.0.0.0", 0))
            sock.setblocking(False)
            self._t, _ = await loop.create_datagram_endpoint(lambda: _Datagram(self), sock=sock)
        else:
            self._t, _ = await loop.create_datagram_endpoint(lambda: _Datagram(self), local_addr=(self.url.host, self.url.port))
        sockname = self._t.get_extra_info("sockname")
        self._local = f"{sockname[0]}:{sockname[1]}"

    def _received(self, data: bytes, addr) -> None:
        if self.url.kind != "udpin" or self._remote == addr:
            self._on_data(data)
            return
        previous, self._remote = self._remote, addr  # (replies made while handling it go to it)
        if self._on_data(data) is False and previous is not None:
            self._remote = previous  # refused: the link stays with its peer
            log.debug("%s: refused datagram from %s:%s", self.url.text, *addr)
        elif previous is not None:
            log.info("%s: peer is now %s:%s", self.url.text, *addr)

    def send(self, chunks: list[bytes]) -> None:
        if self._t is None or self._remote is None:
            return
        for c in chunks:
            self._t.sendto(c, self._remote)

    def close(self) -> None:
        if self._t is not None:
            self._t.close()

    def describe(self) -> str:
        if self.url.kind == "udpout":
            return f"{self.url.text} (sending to {self.url.host}:{self.url.port} from {self._local})"
        return f"{self.url.text} (listening on {self._local})"


class _Stream(asyncio.Protocol):
    def __init__(self, owner: "TcpTransport") -> None:
        self.owner = owner
        self.transport: asyncio.Transport | None = None

    def connection_made(self, transport) -> None:
        self.transport = transport
        self.owner._connected(self)

    def data_received(self, data: bytes) -> None:
        if self.owner._current is self:
            self.owner._on_data(data)

    def connection_lost(self, exc) -> None:
        self.owner._lost(self)


class TcpTransport(Transport):
    """tcpin (server, one client at a time) and tcp (client, reconnecting)."""

    def __init__(self, url: LinkUrl, on_data: OnData, on_reset: OnReset) -> None:
        super().__init__(url, on_data, on_reset)
        self._server: asyncio.base_events.Server | None = None
        self._current: _Stream | None = None
        self._closing = False
        self._task: asyncio.Task | None = None
        self._local = ""

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        if self.url.kind == "tcpin":
            self._server = await loop.create_server(lambda: _Stream(self), self.url.host, self.url.port,
                                                    reuse_address=True)
            s = self._server.sockets[0].getsockname()
            self._local = f"{s[0]}:{s[1]}"
        else:
            self._task = asyncio.ensure_future(self._connect_loop())

    async def _connect_loop(self) -> None:
        loop = asyncio.get_running_loop()
        while not self._closing:
            if self._current is None:
                try:
                    await loop.create_connection(lambda: _Stream(self), self.url.host, self.url.port)
                except OSError:
                    pass
            await asyncio.sleep(1.0)

    def _connected(self, stream: _Stream) -> None:
        old = self._current
        self._current = stream
        sock = stream.transport.get_extra_info("socket")
        if sock is not None:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        peer = stream.transport.get_extra_info("peername")
        log.info("%s: client %s", self.url.text, peer)
        self._on_reset()
        if old is not None and old.transport is not None:
            old.transport.close()

    def _lost(self, stream: _Stream) -> None:
        if self._current is stream:
            self._current = None
            log.info("%s: client gone", self.url.text)

    def send(self, chunks: list[bytes]) -> None:
        cur = self._current
        if cur is None or cur.transport is None or cur.transport.is_closing():
            return
        cur.transport.write(b"".join(chunks))

    def close(self) -> None:
        self._closing = True
        if self._task is not None:
            self._task.cancel()
        if self._current is not None and self._current.transport is not None:
            self._current.transport.close()
        if self._server is not None:
            self._server.close()

    def describe(self) -> str:
        if self.url.kind == "tcpin":
            return f"{self.url.text} (TCP server on {self._local})"
        return f"{self.url.text} (TCP client to {self.url.host}:{self.url.port})"


class PtyTransport(Transport):
    """A pseudo-terminal pair: we hold the master, clients open the slave path."""

    def __init__(self, url: LinkUrl, on_data: OnData, on_reset: OnReset) -> None:
        super().__init__(url, on_data, on_reset)
        self._master = -1
        self._slave = -1
        self.slave_path = ""

    async def start(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave, termios.TCSANOW)
        os.set_blocking(self._master, False)
        self.slave_path = os.ttyname(self._slave)
        asyncio.get_running_loop().add_reader(self._master, self._readable)

    def _readable(self) -> None:
        try:
            data = os.read(self._master, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            return
        if data:
            self._on_data(data)

    def send(self, chunks: list[bytes]) -> None:
        if self._master < 0:
            return
        data = b"".join(chunks)
        try:
            os.write(self._master, data)
        except (BlockingIOError, InterruptedError):
            pass  # nobody reads the slave and its buffer is full: drop, as a serial port would
        except OSError:
            pass

    def close(self) -> None:
        if self._master >= 0:
            try:
                asyncio.get_running_loop().remove_reader(self._master)
            except RuntimeError:
                pass
            os.close(self._master)
            os.close(self._slave)
            self._master = self._slave = -1

    def describe(self) -> str:
        return f"pty {self.slave_path}"


def make_transport(url: LinkUrl, on_data: OnData, on_reset: OnReset) -> Transport:
    if url.kind in ("udpout", "udpin"):
        return UdpTransport(url, on_data, on_reset)
    if url.kind in ("tcpin", "tcp"):
        return TcpTransport(url, on_data, on_reset)
    return PtyTransport(url, on_data, on_reset)
