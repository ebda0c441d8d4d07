"""``flowpilot-sim`` / ``python -m sim``: the simulated quadrotor behind real MAVLink links.

    flowpilot-sim [--listen URL ...] [--speed N] [--lockstep] [--home LAT,LON,ALT]
                  [--wind N,E,D[,GUST_STD]] [--seed N] [--params FILE] [--param NAME=VALUE ...]
                  [--autopilot ardupilot|px4] [--fault [LINK:][in:|out:]SPEC ...] [--signing-key FILE]
                  [--traffic KEY=VALUE,... ...]

Links (``--listen``, repeatable; default ``tcpin:0.0.0.0:5760`` and ``udpout:127.0.0.1:14550``,
like ArduPilot SITL): ``udpout:HOST:PORT``, ``udpin:HOST:PORT``, ``tcpin:HOST:PORT``,
``tcp:HOST:PORT``, ``pty`` (see :mod:`sim.mavlink.transports`).  Link n (in the order given, from 0)
has its own stream rates (parameters SRn_*).  What each link is is printed on stdout at start,
one ``link N: ...`` line each (a pty's slave path among them); a one-line status goes to stderr
every second (mode, armed, altitude, position, simulated time, packet counters, speed).

Time:

* default: real time; ``--speed N``: N times real time (physics, telemetry rates, timeouts all
  in simulated time); ``--speed max``: as fast as the CPU allows (the links are read every
  millisecond of wall time).
* ``--lockstep``: the simulator advances simulated time one frame at a time.  A frame is the
  fastest requested telemetry period, at least 50 Hz: 20 ms, or 10 ms while any link has a
  message at more than 50 Hz (telemetry is capped at 100 Hz); physics runs at 400 Hz inside.
  After sending a frame's telemetry it waits until the *lockstep peer* has sent at least one
  message received after that frame's telemetry went out, then advances the next frame.  The
  peer is the link given by ``--lockstep-link N``, else the first link whose system is not a
  ground station: the first to send SET_ATTITUDE_TARGET or SET_POSITION_TARGET_*, or a
  HEARTBEAT of type MAV_TYPE_ONBOARD_CONTROLLER.  Until a peer is known the simulator runs in
  real time; with ``--lockstep-link`` simulated time stays at 0 until that link's first message
  (heartbeats still go out every second).  If the peer sends nothing for the grace time
  (``--lockstep-grace``, default 0.2 s of wall time, under a companion's 0.5 s telemetry timeout), the simulator stops waiting and runs in
  real time (``--speed N`` with ``--lockstep``: N times real time) until the peer sends again, so
  arming and take-off driven by commands never deadlock.  With a peer that answers every frame with one datagram (one write on TCP), a
  run is deterministic: same seed, same messages from the peer, same flight.

Link faults (``--fault``, repeatable; :mod:`sim.mavlink.faults`): packet loss, latency and jitter,
duplication, reordering, blackouts (once or periodic), byte corruption and a bandwidth cap, per link
and direction, in simulated time and seeded by ``--seed``: ``--fault 0:loss=20``, ``--fault
out:bandwidth=5760`` (a 57600-baud radio), ``--fault 0:blackout=3@40``.  The counters of what each
fault did are logged at exit with the link's own.

Signing (``--signing-key FILE``, :mod:`flowpilot.signing`): every message sent is signed, and
unsigned, wrongly signed, replayed or stale messages are refused and counted (RADIO_STATUS and
RADIO pass unsigned); a SETUP_SIGNING on a trusted link changes the key.

Start: before it opens any link the simulator compiles its kernels (numba), flying a throwaway copy
of the vehicle in memory (:func:`sim.runner.warm_up`); on the first run after an install or an
update that takes a minute or two (a message says so), afterwards about a second.  So no client
ever meets a simulator that stalls to compile.

Traffic (``--traffic``, repeatable; :mod:`sim.mavlink.traffic`): a second vehicle on a straight line
at constant velocity, e.g. ``--traffic east_m=30,north_m=-20,vel_north_m_s=0.8,start_s=20``, reported
at ``rate_hz`` of simulated time as ADSB_VEHICLE (from the autopilot, as ArduPilot's AP_ADSB) and as
GLOBAL_POSITION_INT from its own system id, on every link.

Exit: Ctrl-C or SIGTERM closes the links, logs each link's counters, and exits with status 0.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys

from companion.core.frames import GeodeticPoint

LOCKSTEP_HELP = (
    "advance simulated time one frame (20 ms, or 10 ms when a link wants > 50 Hz telemetry) at a time: "
    "after each frame's telemetry wait until the lockstep peer (--lockstep-link, else the first link "
    "sending SET_ATTITUDE_TARGET/SET_POSITION_TARGET_* or an onboard-controller HEARTBEAT) has sent a "
    "message; after --lockstep-grace s of silence run in real time (at --speed N if given) until it sends again"
)


def _floats(text: str, n_min: int, n_max: int, what: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what}: {text!r} is not comma-separated numbers") from None
    if not n_min <= len(vals) <= n_max or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"{what}: expected {n_min}..{n_max} finite numbers, got {text!r}")
    return vals


def _home(text: str) -> GeodeticPoint:
    lat, lon, alt = _floats(text, 3, 3, "--home LAT,LON,ALT")
    if not (abs(lat) <= 90.0 and abs(lon) <= 180.0):
        raise argparse.ArgumentTypeError(f"--home: latitude/longitude out of range in {text!r}")
    return GeodeticPoint(lat, lon, alt)


def _speed(text: str) -> float:
    if text.lower() in ("max", "inf"):
        return math.inf
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--speed: {text!r} is not a number or 'max'") from None
    if not v > 0.0:
        raise argparse.ArgumentTypeError("--speed must be > 0")
    return v


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"--param expects NAME=VALUE, got {text!r}")
    try:
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--param {name}: {value!r} is not a number") from None


def _traffic(text: str):
    from sim.mavlink.traffic import TrafficVehicle

    try:
        return TrafficVehicle.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="flowpilot-sim",
        description="A simulated IRIS quadrotor (ArduCopter or PX4 face) behind MAVLink 2 links.",
        epilog="Lockstep: " + LOCKSTEP_HELP + ". Until a peer is known it runs in real time; with "
               "--lockstep-link, simulated time stays at 0 until that link's first message. Deterministic "
               "when the peer answers each frame with one datagram: same seed, same flight.",
    )
    p.add_argument("--listen", action="append", metavar="URL",
                   help="link URL: udpout:HOST:PORT, udpin:HOST:PORT, tcpin:HOST:PORT, tcp:HOST:PORT or pty "
                        "(repeatable; default tcpin:0.0.0.0:5760 and udpout:127.0.0.1:14550)")
    p.add_argument("--speed", type=_speed, default=1.0, metavar="N",
                   help="N times real time, or 'max' (default 1); with --lockstep, the pace while no peer "
                        "answers (connecting, a take-off driven by commands)")
    p.add_argument("--lockstep", action="store_true", help=LOCKSTEP_HELP)
    p.add_argument("--lockstep-link", type=int, metavar="N", help="index (from 0, in --listen order) of the lockstep peer")
    p.add_argument("--lockstep-grace", type=float, default=0.2, metavar="S",
                   help="wall seconds to wait for the lockstep peer before running in real time (default 0.2, under a "
                        "companion's 0.5 s telemetry timeout)")
    p.add_argument("--home", type=_home, default=GeodeticPoint(19.5105, -99.1290, 2240.0), metavar="LAT,LON,ALT",
                   help="start point, degrees and metres AMSL (default 19.5105,-99.1290,2240)")
    p.add_argument("--wind", type=lambda t: _floats(t, 3, 4, "--wind N,E,D[,GUST_STD]"), metavar="N,E,D[,GUST_STD]",
                   help="steady wind NED m/s (toward), optional gust standard deviation m/s")
    p.add_argument("--sensor-noise", type=lambda t: _floats(t, 4, 4, "--sensor-noise POS,VEL,ATT,RATE"),
                   metavar="POS,VEL,ATT,RATE", help="telemetry noise std: m, m/s, rad, rad/s (default none)")
    p.add_argument("--seed", type=int, default=0, help="seed of the gusts, the sensor noise and the link faults (default 0)")
    p.add_argument("--fault", action="append", default=[], metavar="[LINK:][in:|out:]SPEC",
                   help="link faults, e.g. 'loss=20', '0:latency=200,jitter=50', 'out:bandwidth=5760', "
                        "'blackout=5@30' (5 s from 30 s), 'blackout=1@10/20' (every 20 s), 'corrupt=1e-4', "
                        "'dup=1', 'reorder=2'; in = what the vehicle receives, out = what it sends, neither: both "
                        "(see sim.mavlink.faults); repeatable")
    p.add_argument("--params", metavar="FILE", help="parameter file (MAVProxy .parm: NAME VALUE a line)")
    p.add_argument("--param", action="append", type=_param, default=[], metavar="NAME=VALUE",
                   help="set one parameter after --params (repeatable)")
    p.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot",
                   help="personality: ArduCopter (default) or PX4")
    p.add_argument("--gps-delay", type=float, default=3.0, metavar="S",
                   help="simulated seconds until the GPS fix (default 3)")
    p.add_argument("--traffic", action="append", default=[], type=_traffic, metavar="KEY=VALUE,...",
                   help="a second vehicle on a straight line, reported at a few Hz as ADSB_VEHICLE from the autopilot "
                        "and as GLOBAL_POSITION_INT from its own system id on every link: east_m, north_m (from home), "
                        "vel_east_m_s, vel_north_m_s, start_s (simulated time it starts moving), alt_m, system_id "
                        "(default 2), icao (default 0xC0FFEE), rate_hz (default 4); repeatable")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing key file (64 hex digits, mode 0600; companion signing-key new FILE): sign "
                        "everything sent, refuse unsigned, wrongly signed and replayed messages (RADIO_STATUS excepted)")
    p.add_argument("--status-interval", type=float, default=1.0, metavar="S", help="status line period (wall s)")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    p.add_argument("-q", "--quiet", action="store_true", help="warnings only")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else (logging.WARNING if args.quiet else logging.INFO),
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s", stream=sys.stderr)
    log = logging.getLogger("flowpilot-sim")

    import time

    from sim.physics.environment import SensorNoise, Wind
    from sim.autopilot.personality import PERSONALITIES
    from sim.mavlink import MavlinkVehicle, SimConfig
    from sim.runner import Pacing, run_forever, warm_up
    from sim.mavlink.transports import parse_url

    urls_text = args.listen or ["tcpin:0.0.0.0:5760", "udpout:127.0.0.1:14550"]
    try:
        urls = [parse_url(u) for u in urls_text]
    except ValueError as exc:
        log.error("%s", exc)
        return 2
    from sim.mavlink.faults import parse_fault

    faults: dict = {}
    try:
        for text in args.fault:
            faults = parse_fault(text, faults)
    except ValueError as exc:
        log.error("--fault: %s", exc)
        return 2
    if any(link is not None and link >= len(urls) for link in faults):
        log.error("--fault: there are %d links (0..%d)", len(urls), len(urls) - 1)
        return 2
    if args.lockstep_link is not None and not args.lockstep:
        log.error("--lockstep-link only makes sense with --lockstep")
        return 2
    if args.lockstep_link is not None and not 0 <= args.lockstep_link < len(urls):
        log.error("--lockstep-link %d: there are %d links (0..%d)", args.lockstep_link, len(urls), len(urls) - 1)
        return 2
    signing_key = None
    if args.signing_key:
        from flowpilot.signing import KeyFileError, load_key_file

        try:
            signing_key = load_key_file(args.signing_key)
        except KeyFileError as exc:
            log.error("--signing-key: %s", exc)
            return 2
    wind = Wind()
    if args.wind:
        w = args.wind
        wind = Wind(steady_ned_m_s=w[:3], gust_std_m_s=w[3] if len(w) > 3 else 0.0, seed=args.seed)
    noise = SensorNoise(*args.sensor_noise) if args.sensor_noise else SensorNoise()
    try:
        config = SimConfig(personality=PERSONALITIES[args.autopilot], home=args.home, params_file=args.params,
                           param_overrides=tuple(args.param), wind=wind, noise=noise, seed=args.seed,
                           gps_fix_delay_s=args.gps_delay,
                           lockstep_link=args.lockstep_link if args.lockstep else None,
                           unix_epoch_usec=int(time.time() * 1e6), signing_key=signing_key,
                           traffic=tuple(args.traffic))
        sim = MavlinkVehicle(config)
        pacing = Pacing(speed=args.speed, lockstep=args.lockstep, grace_s=args.lockstep_grace)
    except (ValueError, KeyError, OSError) as exc:
        log.error("%s", exc)
        return 2

    from flowpilot.compiled import run_with_notice

    run_with_notice(lambda: warm_up(config), "compiling the simulator's kernels (first run after install/update, "
                    "a minute or two)...", log)

    def announce(described: list[str]) -> None:
        speed = "max speed" if math.isinf(args.speed) else f"speed x{args.speed:g}"
        mode = (f"lockstep ({speed} without a peer)" if args.speed != 1.0 else "lockstep") if args.lockstep else speed
        print(f"flowpilot-sim: {args.autopilot}, home {args.home.lat_deg:.6f},{args.home.lon_deg:.6f},"
              f"{args.home.alt_m:.1f}, {mode}", flush=True)
        for i, d in enumerate(described):
            print(f"link {i}: {d}", flush=True)

    try:
        run_forever(sim, urls, pacing, announce, args.status_interval, faults=faults, fault_seed=args.seed)
    except OSError as exc:
        log.error("%s", exc)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
