"""MAVLink connection URLs as pymavlink and MAVProxy users write them, parsed into an
:class:`Endpoint`; the one grammar of the companion (:mod:`companion.mavlink.link`) and the
simulator (:mod:`sim.mavlink.transports`), which open the transports.

``udpin:HOST:PORT``    listen on a UDP port; replies go to the last sender (``udp:`` is the same)
``udpout:HOST:PORT``   send to HOST:PORT from an ephemeral port, read the replies
``tcp:HOST:PORT``      connect to a TCP server (SITL's ``tcp:127.0.0.1:5760``)
``tcpin:HOST:PORT``    accept one TCP client at a time
``/dev/ttyAMA0,921600`` or ``serial:/dev/ttyUSB0:57600``  a serial port at a baud rate (57600
                       when not given)
``pty``                (the simulator's side only) a pseudo-terminal pair for serial clients
"""

from __future__ import annotations

from dataclasses import dataclass, field

_KINDS = ("udpin", "udpout", "tcp", "tcpin", "serial", "pty")


class LinkError(ValueError):
    """A connection URL that cannot be used, with what is allowed."""


@dataclass(frozen=True)
class Endpoint:
    """A parsed connection URL; ``text`` is the URL as written."""

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 57600
    text: str = field(default="", compare=False)

    @property
    def datagram(self) -> bool:
        return self.kind in ("udpin", "udpout")

    def __str__(self) -> str:
        if self.text:
            return self.text
        if self.kind == "serial":
            return f"{self.device},{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"


def parse_url(url: str) -> Endpoint:
    """An :class:`Endpoint` from a pymavlink/MAVProxy connection string; :class:`LinkError` (a
    ValueError) naming the problem and what is allowed otherwise.  Port 0 (any free port) is
    allowed where the address is ours to bind: udpin and tcpin."""
    text = url.strip()
    if text == "pty":
        return Endpoint("pty", text=text)
    if text.startswith("/dev/") or text.startswith("serial:") or text.upper().startswith("COM"):
        body = text[len("serial:"):] if text.startswith("serial:") else text
        for sep in (",", ":"):
            if sep in body and body.rsplit(sep, 1)[1].isdigit():
                device, baud = body.rsplit(sep, 1)
                return Endpoint("serial", device=device, baud=int(baud), text=text)
        return Endpoint("serial", device=body, text=text)
    kind, sep, rest = text.partition(":")
    kind = {"udp": "udpin"}.get(kind, kind)
    if not sep or kind not in _KINDS:
        raise LinkError(
            f"cannot use connection {url!r}: write udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
            "tcpin:HOST:PORT or a serial device like /dev/ttyAMA0,921600"
        )
    host, sep, port = rest.rpartition(":")
    lowest = 0 if kind in ("udpin", "tcpin") else 1
    if not sep or not port.isdigit() or not lowest <= int(port) < 65536:
        raise LinkError(f"cannot use connection {url!r}: {kind} needs HOST:PORT with a port {lowest}..65535")
    return Endpoint(kind, host=host or "0.0.0.0", port=int(port), text=text)
