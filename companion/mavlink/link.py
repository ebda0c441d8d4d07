"""MAVLink connection URLs and thin asyncio transports: bytes in, bytes out, nothing else.

URLs as pymavlink and MAVProxy users write them:

``udpin:HOST:PORT``    listen on a UDP port; replies go to the last sender (``udp:`` is the same)
``udpout:HOST:PORT``   send to HOST:PORT from an ephemeral port, read the replies
``tcp:HOST:PORT``      connect to a TCP server (SITL's ``tcp:127.0.0.1:5760``)
``tcpin:HOST:PORT``    accept one TCP client at a time
``/dev/ttyAMA0,921600`` or ``serial:/dev/ttyUSB0:57600``  a serial port at a baud rate (57600
                       when not given)
``pty``                (the simulator's side only) a pseudo-terminal pair for serial clients

The one parser, :func:`flowpilot.endpoints.parse_url`, serves both the companion and the simulator
(:mod:`sim.mavlink.transports`).

A transport keeps no protocol state: :meth:`Transport.send` writes one datagram or a chunk of the
stream, :meth:`Transport.recv` returns the next chunk received (``b""`` once closed) and
``last_received_s`` when it arrived (UDP: the kernel's timestamp of the datagram).  Parsing
belongs to :mod:`companion.mavlink.session`.
"""

from __future__ import annotations

import asyncio
import logging
import os
import socket
import struct
import time

from flowpilot.endpoints import Endpoint, LinkError, parse_url  # noqa: F401  (the face of this module)

log = logging.getLogger(__name__)


class Transport:
    """The common face of every transport.  ``datagram``: each chunk received is a whole datagram
    (UDP), so a packet cannot continue into the next one."""

    datagram = False

    datagram = False  # recv() gives whole datagrams (UDP), not pieces of a byte stream

    def __init__(self) -> None:
        self._queue: asyncio.Queue[tuple[bytes, float, object]] = asyncio.Queue()
        self.bytes_in = 0
        self.bytes_out = 0
        self.closed = False
        self.last_received_s = 0.0  # when the chunk recv() returned last arrived (time.perf_counter())
        self.last_sender = None  # who sent it (UDP: the address)
        # UDP udpin: replies go to the last sender, or (True) only to one the caller confirmed
        # (confirm_sender: a signed link must not follow a datagram whose messages it refused)
        self.confirm_peers = False

    def _received(self, data: bytes, received_s: float | None = None, sender=None) -> None:
        self.bytes_in += len(data)
        self._queue.put_nowait((data, time.perf_counter() if received_s is None else received_s, sender))

    def _lost(self) -> None:
        self.closed = True
        self._queue.put_nowait((b"", time.perf_counter(), None))

    async def recv(self) -> bytes:
        """The next chunk received; b"" when the transport is closed.  ``last_received_s`` is then
        when it arrived, ``last_sender`` who sent it."""
        if self.closed and self._queue.empty():
            return b""
        data, self.last_received_s, self.last_sender = await self._queue.get()
        return data

    def confirm_sender(self) -> None:
        """The chunk recv() returned last was the peer's: replies go to its sender (UDP)."""

    def send(self, data: bytes) -> bool:
        """Send now; False when there is nowhere to send yet (no peer) or the link is closed."""
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


def _kernel_clock_offset_s() -> float:
    """time.perf_counter() minus the wall clock (CLOCK_REALTIME, the clock of SO_TIMESTAMPNS)."""
    return time.perf_counter() - time.time()


class UdpTransport(Transport):
    """A UDP socket read by the event loop's reader callback: every datagram waiting in the socket
    is read at each wake-up (so a companion that fell behind sees the newest telemetry at once,
    not one datagram per loop iteration), each stamped with the kernel's arrival time
    (SO_TIMESTAMPNS) where the platform has it."""

    datagram = True

    def __init__(self, sock: socket.socket) -> None:
        super().__init__()
        self.peer = None
        self._sock = sock
        self._stamps = hasattr(socket, "SO_TIMESTAMPNS")
        if self._stamps:
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_TIMESTAMPNS, 1)
            except OSError:
                self._stamps = False
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(sock.fileno(), self._readable)

    def _readable(self) -> None:
        offset = _kernel_clock_offset_s()
        while not self.closed:
            try:
                if self._stamps:
                    data, anc, _flags, addr = self._sock.recvmsg(65536, 64)
                else:
                    data, addr = self._sock.recvfrom(65536)
                    anc = ()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # e.g. ICMP port unreachable reported on the socket
                log.debug("udp error: %s", exc)
                return
            received_s = None
            for level, kind, raw in anc:
                if level == socket.SOL_SOCKET and kind == socket.SO_TIMESTAMPNS and len(raw) >= 16:
                    sec, nsec = struct.unpack("qq", raw[:16])
                    received_s = min(sec + nsec * 1e-9 + offset, time.perf_counter())
            if not self.confirm_peers:
                self.peer = addr
            self._received(data, received_s, addr)

    def confirm_sender(self) -> None:
        if self.last_sender is not None and not self._fixed_peer:
            self.peer = self.last_sender

    _fixed_peer = False  # udpout: the peer is the URL's, whoever sends

    def send(self, data: bytes) -> bool:
        if self.closed or self.peer is None:
            return False
        try:
            self._sock.sendto(data, self.peer)
        except (BlockingIOError, InterruptedError):
            return False  # the socket buffer is full: this datagram is lost, as on a radio link
        except OSError as exc:
            log.debug("udp send: %s", exc)
            return False
        self.bytes_out += len(data)
        return True

    def close(self) -> None:
        if not self.closed:
            try:
                self._loop.remove_reader(self._sock.fileno())
            except (RuntimeError, ValueError):
                pass
            self._sock.close()
        self.closed = True


class _StreamProtocol(asyncio.Protocol):
    def __init__(self, owner: "StreamTransport") -> None:
        self.owner = owner

    def connection_made(self, transport) -> None:
        self.owner._t = transport

    def data_received(self, data: bytes) -> None:
        self.owner._received(data)

    def connection_lost(self, exc) -> None:
        self.owner._t = None
        if not self.owner.server_side:
            self.owner._lost()


class StreamTransport(Transport):
    """TCP client or server side (one client at a time on the server)."""

    def __init__(self, server_side: bool = False) -> None:
        super().__init__()
        self.server_side = server_side
        self._t: asyncio.Transport | None = None
        self._server: asyncio.AbstractServer | None = None

    def send(self, data: bytes) -> bool:
        if self._t is None or self.closed:
            return False
        self._t.write(data)
        self.bytes_out += len(data)
        return True

    def close(self) -> None:
        if self._t is not None:
            self._t.close()
        if self._server is not None:
            self._server.close()
        self.closed = True


class SerialTransport(Transport):
    def __init__(self, port) -> None:
        super().__init__()
        self._port = port
        self._fd = port.fileno()

    def _readable(self) -> None:
        try:
            data = os.read(self._fd, 4096)
        except OSError:
            data = b""
        if data:
            self._received(data)
        else:
            asyncio.get_running_loop().remove_reader(self._fd)
            self._lost()

    def send(self, data: bytes) -> bool:
        if self.closed:
            return False
        self._port.write(data)
        self.bytes_out += len(data)
        return True

    def close(self) -> None:
        if not self.closed:
            try:
                asyncio.get_running_loop().remove_reader(self._fd)
            except RuntimeError:
                pass
            self._port.close()
        self.closed = True


async def open_transport(endpoint: Endpoint | str) -> Transport:
    """Open a transport; raises OSError (address in use, refused, no device) with the URL named."""
    ep = parse_url(endpoint) if isinstance(endpoint, str) else endpoint
    loop = asyncio.get_running_loop()
    try:
        if ep.kind in ("udpin", "udpout"):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.setblocking(False)
                sock.bind((ep.host, ep.port) if ep.kind == "udpin" else ("0.0.0.0", 0))
            except OSError:
                sock.close()
                raise
            t = UdpTransport(sock)
            if ep.kind == "udpout":
                t.peer = (ep.host, ep.port)
                t._fixed_peer = True
            return t
        if ep.kind == "tcp":
            s = StreamTransport()
            await loop.create_connection(lambda: _StreamProtocol(s), ep.host, ep.port)
            return s
        if ep.kind == "tcpin":
            s = StreamTransport(server_side=True)
            s._server = await loop.create_server(lambda: _StreamProtocol(s), ep.host, ep.port)
            return s
        import serial  # pyserial, installed with pymavlink's tools

        port = serial.Serial(ep.device, ep.baud, timeout=0)
        t2 = SerialTransport(port)
        loop.add_reader(t2._fd, t2._readable)
        return t2
    except OSError as exc:
        raise OSError(exc.errno, f"cannot open {ep}: {exc.strerror or exc}") from exc
