"""The ``companion`` command."""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
import time
from pathlib import Path

log = logging.getLogger("companion")


def _progress_printer(stream=None):
    """A progress callback drawing one updating line on a terminal, or a line every 10 s
    of simulated time otherwise (on stderr unless told)."""
    stream = sys.stderr if stream is None else stream
    tty = stream.isatty()
    start = time.monotonic()
    last_line = [-10.0]

    def show(t_s: float, total_s: float) -> None:
        frac = min(1.0, t_s / total_s) if total_s > 0 else 1.0
        wall = time.monotonic() - start
        rate = t_s / wall if wall > 0 else 0.0
        if tty:
            bar = "#" * int(30 * frac)
            stream.write(f"\r  [{bar:<30}] t = {t_s:6.1f} / {total_s:.0f} s  ({rate:5.0f}x real time)")
            stream.flush()
        elif t_s - last_line[0] >= 10.0:
            last_line[0] = t_s
            stream.write(f"  t = {t_s:6.1f} / {total_s:.0f} s ({rate:.0f}x real time)\n")
            stream.flush()

    def done() -> None:
        if tty:
            stream.write("\n")
            stream.flush()

    show.done = done  # type: ignore[attr-defined]
    return show


_SUMMARY_KEYS = (
    ("status", "status", ""),
    ("t_velocity_converged_s", "speed error first < 0.01 m/s", "s"),
    ("t_velocity_settled_s", "speed error < 0.01 m/s from", "s"),
    ("max_speed_error_after_settled_m_s", "largest speed error after that", "m/s"),
    ("t_path_within_0_5m_s", "within 0.5 m of the path from", "s"),
    ("t_path_settled_s", "within 0.05 m of the path from", "s"),
    ("final_speed_m_s", "final speed", "m/s"),
    ("min_clearance_m", "closest approach to an obstacle", "m"),
    ("collided", "collided", ""),
    ("max_tilt_deg", "largest tilt", "deg"),
    ("laps", "laps", ""),
)


def print_summary(report: dict, stream=None) -> None:
    stream = sys.stdout if stream is None else stream
    width = max(len(label) for _, label, _ in _SUMMARY_KEYS)
    for key, label, unit in _SUMMARY_KEYS:
        if key not in report:
            continue
        value = report[key]
        text = "never" if value is None and key.startswith("t_") else ("-" if value is None else value)
        stream.write(f"  {label:<{width}}  {text} {unit if value is not None else ''}\n".rstrip() + "\n")


def _load(path: str):
    """The mission, or None with its problems printed (file, line and field of each)."""
    from companion.mission import MissionError, load_mission

    try:
        return load_mission(path)
    except MissionError as e:
        print(str(e), file=sys.stderr)
        return None


def _write_outputs(log_obj, report: dict, args) -> None:
    from companion.app import plots

    if args.report:
        Path(args.report).parent.mkdir(parents=True, exist_ok=True)
        Path(args.report).write_text(json.dumps(report, indent=2) + "\n")
        print(f"report: {args.report}")
    if args.plot and log_obj is not None and len(log_obj):
        for p in plots.write_figures(log_obj, args.plot):
            print(f"figure: {p}")


def cmd_simulate(args) -> int:
    from companion.core.field import FieldOptions
    from companion.app.flightlog import FlightLog, FlightLogWriter
    from companion.app.simulate import SimulationSetup, law_overrides, simulate

    mission = _load(args.mission)
    if mission is None:
        return 2
    options = {"published": FieldOptions.published(), "default": FieldOptions.default(), None: None}[args.field]
    # the mission file's simulation: section gives the defaults, the flags override them
    overrides = dict(saturators=args.saturators, duration_s=args.duration, field_options=options,
                     **law_overrides(args.law))
    if args.fidelity is not None:
        overrides["fidelity"] = args.fidelity
    if args.autopilot is not None:
        overrides["autopilot"] = args.autopilot
    if args.wind is not None:
        wind = [x for part in args.wind for x in part]
        if len(wind) not in (3, 4):
            print(f"simulate: --wind takes N,E,D[,GUST_STD] (or N E D), got {len(wind)} numbers", file=sys.stderr)
            return 2
        overrides["wind_ned_m_s"] = tuple(wind[:3])
        if len(wind) > 3:
            overrides["gust_std_m_s"] = wind[3]
    if args.gust_std is not None:
        overrides["gust_std_m_s"] = args.gust_std
    if args.gust_time_constant is not None:
        overrides["gust_time_constant_s"] = args.gust_time_constant
    if args.sensor_noise is not None:
        overrides["sensor_noise"] = tuple(args.sensor_noise)
    if args.seed is not None:
        overrides["seed"] = args.seed
    try:
        setup = SimulationSetup.from_mission(mission, **overrides)
    except ValueError as exc:
        print(f"simulate: {exc}", file=sys.stderr)
        return 2
    from flowpilot import compiled as _compiled_cache

    if not _compiled_cache.is_warm():
        print("compiling the guidance and plant kernels (once after an install or an update, a minute or two)")
    world = ""
    if any(setup.wind_ned_m_s) or setup.gust_std_m_s or any(setup.sensor_noise):
        world = (f", wind {' '.join(f'{x:g}' for x in setup.wind_ned_m_s)} m/s NED, gusts {setup.gust_std_m_s:g} m/s, "
                 f"noise {','.join(f'{x:g}' for x in setup.sensor_noise)}, seed {setup.seed}")
    autopilot = f" ({setup.autopilot})" if setup.fidelity == "autopilot" else ""
    print(f"simulating {mission.name} ({setup.fidelity} fidelity{autopilot}, "
          f"{setup.saturators or mission.gains.saturators} saturators{world})")
    show = _progress_printer()
    started = time.monotonic()
    result = simulate(mission, setup, progress=show)
    show.done()
    wall = time.monotonic() - started
    report = dict(result.report, wall_time_s=round(wall, 3))
    log_obj = FlightLog(result.meta, result.columns)
    if args.log:
        with FlightLogWriter(args.log, result.meta) as w:
            for row in result.rows:
                w.append(row)
        print(f"log: {args.log}")
    print_summary(report)
    _write_outputs(log_obj, report, args)
    return 0


def cmd_campaign(args) -> int:
    from companion.app.campaign import CampaignSpecError, format_table, load_spec, run_campaign, summarize
    from companion.mission import MissionError

    try:
        spec = load_spec(args.spec)
    except CampaignSpecError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    if args.flights is not None or args.seed is not None:
        from dataclasses import replace

        spec = replace(spec, flights=args.flights or spec.flights, seed=spec.seed if args.seed is None else args.seed)
    where = f"the Dask cluster at {args.scheduler}" if args.scheduler else f"{args.workers or 'all'} local workers"
    print(f"campaign {args.spec}: {spec.flights} flights, seed {spec.seed}, on {where}, into {args.out}/")
    started = time.monotonic()
    try:
        records = run_campaign(spec, args.out, workers=args.workers, scheduler=args.scheduler, progress=not args.quiet)
    except MissionError as exc:  # the site's own mission does not load
        print(str(exc), file=sys.stderr)
        return 2
    wall = time.monotonic() - started
    sys.stdout.write(format_table(summarize(records)))
    print(f"  {'wall time':<27}  {wall:.1f} s ({len(records) / wall:.1f} flights/s)")
    out = Path(args.out)
    for name in ("flights.jsonl", "summary.txt", "clearance.png", "failures.png"):
        print(f"{name.split('.')[0]}: {out / name}")
    failed = sum(1 for r in records if r["status"] != "completed")
    if failed:
        print(f"failures: {failed} mission files in {out / 'failures'} (replay one: companion simulate FILE)")
    return 0 if failed == 0 else 1


def _wind_arg(text: str) -> list[float]:
    """--wind N,E,D[,GUST_STD] (flowpilot-sim's form) or one number of --wind N E D."""
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--wind: {text!r} is not comma-separated numbers") from None
    if not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"--wind: {text!r} is not finite")
    return values


def _noise_arg(text: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 4 or not all(math.isfinite(v) and v >= 0.0 for v in values):
        raise argparse.ArgumentTypeError(f"--sensor-noise POS,VEL,ATT,RATE: expected 4 numbers >= 0, got {text!r}")
    return values


def _signing_key(args) -> tuple[bytes | None, str | None]:
    """(the key of --signing-key, None) or (None, why it cannot be used)."""
    if not getattr(args, "signing_key", None):
        return None, None
    from flowpilot.signing import KeyFileError, load_key_file

    if getattr(args, "backend", "pymavlink") == "mavsdk":
        from companion.mavlink.backends import MAVSDK_NO_SIGNING

        return None, f"--signing-key with --backend mavsdk: {MAVSDK_NO_SIGNING}"
    try:
        return load_key_file(args.signing_key), None
    except KeyFileError as exc:
        return None, f"--signing-key: {exc}"


def cmd_signing_key(args) -> int:
    from flowpilot.signing import KeyFileError, new_key_file

    try:
        new_key_file(args.file)
    except KeyFileError as exc:
        print(f"signing-key new: {exc}", file=sys.stderr)
        return 2
    print(f"{args.file}: a new signing key (mode 0600); give it to both sides: flowpilot-sim --signing-key "
          f"{args.file}, companion fly ... --signing-key {args.file}")
    return 0


def cmd_check(args) -> int:
    from companion.mission.layout import describe_layout

    mission = _load(args.mission)
    if mission is None:
        return 2
    n = len(mission.obstacles)
    print(f"{args.mission}: ok ({mission.name}: {type(mission.path).__name__}, {n} obstacle{'s' if n != 1 else ''}, "
          f"speed {mission.speed_m_s} m/s, altitude {mission.altitude_m} m)")
    for line in describe_layout(mission):
        print(f"  {line}")
    if not args.connect:
        if args.obstacles_from_fence:
            print("--obstacles-from-fence needs --connect URL: the fence is the autopilot's", file=sys.stderr)
            return 2
        return 0
    if problem := _fence_backend_problem(args):
        print(problem, file=sys.stderr)
        return 2
    key, problem = _signing_key(args)
    if problem:
        print(problem, file=sys.stderr)
        return 2
    import asyncio

    from companion.app.flight import Flight, FlyOptions

    flight = Flight(mission, FlyOptions(connect=args.connect, backend=args.backend, check_only=True,
                                        status_line=False, connect_timeout_s=args.timeout,
                                        ready_timeout_s=args.ready_timeout, signing_key=key,
                                        obstacles_from_fence=args.obstacles_from_fence))
    report = asyncio.run(flight.run())
    if report.get("refused"):
        print(f"{args.connect}: refused: {report['refused']}", file=sys.stderr)
        return 3
    if args.obstacles_from_fence:
        m = flight.mission
        print(f"{args.connect}: the autopilot's fence gives {len(m.obstacles)} obstacle(s) and a fence of "
              f"{m.limits.fence.radius_m:.2f} m")
        for note in flight.fence_notes:
            print(f"  {note}")
    print(f"{args.connect}: ok ({flight.pre.firmware}, thrust as {flight.pre.thrust_mode}, "
          f"hover thrust {flight.pre.hover_thrust_norm:.3f})")
    return 0


def _fence_backend_problem(args) -> str | None:
    if args.obstacles_from_fence and args.backend == "mavsdk":
        from companion.app.fence import MAVSDK_NO_FENCE

        return f"--obstacles-from-fence with --backend mavsdk: {MAVSDK_NO_FENCE}"
    return None


def cmd_fly(args) -> int:
    import asyncio

    from companion.app.flight import Flight, FlyOptions
    from companion.app.flightlog import read_flight_log

    mission = _load(args.mission)
    if mission is None:
        return 2
    if args.takeoff and not args.arm:
        print("--takeoff needs --arm: the companion takes off only when it also arms (asked explicitly)", file=sys.stderr)
        return 2
    key, problem = _signing_key(args)
    problem = problem or _fence_backend_problem(args)
    if not problem and args.watch_obstacles and args.obstacles_from_fence:
        problem = ("--watch-obstacles with --obstacles-from-fence: the obstacles come from one place, the mission's "
                   "files or the autopilot's fence (whose changes --obstacles-from-fence applies in flight)")
    if problem:
        print(problem, file=sys.stderr)
        return 2
    if mission.followed and args.backend == "mavsdk":
        from companion.mavlink.backends import MAVSDK_NO_TRAFFIC

        names = ", ".join(f"{o.name or '(unnamed)'} ({o.follow})" for o in mission.followed)
        print(f"{args.mission}: obstacles {names} follow other systems: {MAVSDK_NO_TRAFFIC}", file=sys.stderr)
        return 2
    options = FlyOptions(
        connect=args.connect,
        backend=args.backend,
        arm=args.arm,
        takeoff=args.takeoff,
        log_dir=Path(args.log_dir),
        report=Path(args.report) if args.report else None,
        connect_timeout_s=args.timeout,
        status_line=not args.quiet,
        ready_timeout_s=args.ready_timeout,
        handback_timeout_s=args.handback_timeout,
        signing_key=key,
        watch_obstacles=args.watch_obstacles,
        obstacles_from_fence=args.obstacles_from_fence,
        fence_poll_s=args.fence_poll,
    )
    flight = Flight(mission, options)
    report = asyncio.run(flight.run())
    print_summary(report)
    if flight.csv is not None:
        print(f"log: {flight.csv_path}\ntlog: {flight.tlog_path}")
    _write_outputs(read_flight_log(flight.csv_path) if flight.rows else None, report, args)
    if report.get("refused"):
        return 3
    return 0 if report.get("status") in ("completed",) else 1


def cmd_schema(args) -> int:
    from companion.mission.json_schema import schema_text

    sys.stdout.write(schema_text(obstacles=args.obstacles))
    return 0


def _home_arg(text: str):
    from companion.core.frames import GeodeticPoint

    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values) or abs(values[0]) > 90 or abs(values[1]) > 180:
        raise argparse.ArgumentTypeError(f"--home LAT,LON[,ALT]: degrees (WGS-84) and metres, got {text!r}")
    return GeodeticPoint(*values)


def cmd_export_plan(args) -> int:
    from companion.mission.qgc_plan import plan_text

    mission = _load(args.mission)
    if mission is None:
        return 2
    if mission.home is not None and args.home is not None and args.home != mission.home:
        print(f"export-plan: {args.mission} has its own home; --home is only for a mission without one", file=sys.stderr)
        return 2
    try:
        text = plan_text(mission, args.home)
    except ValueError as exc:
        print(f"export-plan: {exc} with --home LAT,LON[,ALT]", file=sys.stderr)
        return 2
    if args.output:
        Path(args.output).write_text(text)
        n = len(mission.obstacles)
        print(f"plan: {args.output} ({n} exclusion circle{'s' if n != 1 else ''}, fence radius "
              f"{mission.limits.fence.radius_m:g} m)")
    else:
        sys.stdout.write(text)
    return 0


def cmd_fence(args) -> int:
    """``companion fence upload MISSION`` / ``companion fence download``: the autopilot's own fence."""
    import asyncio

    from companion.app import fence

    key, problem = _signing_key(args)
    if problem:
        print(problem, file=sys.stderr)
        return 2
    mission = None
    if args.fence_command == "upload":
        mission = _load(args.mission)
        if mission is None:
            return 2

    async def run() -> int:
        want_home = args.fence_command == "download" or mission.home is None
        backend, vehicle_home = await fence.connected(args.connect, args.timeout, key, want_home=want_home)
        try:
            if args.fence_command == "upload":
                home = mission.home or vehicle_home
                items = fence.items_of_mission(mission, home)
                back = await fence.upload(backend, items)
                print(f"{args.connect}: fence written and read back: {fence.describe(back)} "
                      f"(home {home.lat_deg:.7f}, {home.lon_deg:.7f}{' from HOME_POSITION' if mission.home is None else ''})")
                return 0
            items = await fence.download(backend)
            text = json.dumps(fence.plan_of_items(items, vehicle_home), indent=4, sort_keys=True) + "\n"
            if args.output:
                Path(args.output).write_text(text)
                print(f"{args.connect}: fence ({fence.describe(items)}) written to {args.output}")
            else:
                sys.stdout.write(text)
            return 0
        finally:
            await backend.close()

    try:
        return asyncio.run(run())
    except (RuntimeError, OSError, ValueError) as exc:
        print(f"fence {args.fence_command}: {exc}", file=sys.stderr)
        return 3


def cmd_plot(args) -> int:
    from companion.app import plots
    from companion.app.flightlog import read_flight_log
    from companion.mission.report import Status, flight_report

    log_obj = read_flight_log(args.log)
    out = args.out or str(Path(args.log).with_suffix("")) + "_plots"
    for p in plots.write_figures(log_obj, out):
        print(f"figure: {p}")
    if len(log_obj):
        report = flight_report(log_obj.columns, Status(log_obj.meta.get("status", "incomplete")))
        if "status" not in log_obj.meta:  # a log does not know how its flight ended
            report.pop("status")
        print_summary(report)
    return 0


def cmd_demo(args) -> int:
    """Start the built-in simulator, fly a mission against it over UDP, show the result."""
    import socket
    import subprocess

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sim_cmd = [sys.executable, "-m", "sim", "--listen", f"udpout:127.0.0.1:{port}", "--speed", str(args.speed),
               "--param", "GUID_OPTIONS=8", "-q"]
    print(f"starting the simulator: {' '.join(sim_cmd[1:])}")
    with open(out / "sim.log", "w") as sim_log:
        sim = subprocess.Popen(sim_cmd, stdout=sim_log, stderr=subprocess.STDOUT)
        try:
            # the simulator compiles its kernels before it answers (a minute on a first run), hence the
            # long wait for its heartbeat; nobody hands control back in a demo, hence no wait for that
            fly_args = build_parser().parse_args([
                "fly", args.mission, "--connect", f"udpin:127.0.0.1:{port}", "--arm", "--takeoff",
                "--log-dir", str(out / "logs"), "--report", str(out / "report.json"), "--plot", str(out),
                "--timeout", "600", "--handback-timeout", "0",
            ])
            print(f"flying {args.mission} against it (simulated time runs {args.speed}x real time)")
            rc = cmd_fly(fly_args)
        finally:
            sim.send_signal(signal.SIGINT)
            try:
                sim.wait(10)
            except subprocess.TimeoutExpired:
                sim.kill()
    return rc


READY_TIMEOUT_S = 120.0  # companion.app.flight.READY_TIMEOUT_S (not imported: the parser loads no numba)
HANDBACK_TIMEOUT_S = 120.0  # companion.app.flight.HANDBACK_TIMEOUT_S
READY_HELP = (f"preflight waits this long (default {READY_TIMEOUT_S:g}) for the vehicle to be ready: heartbeat, "
              "attitude, local position, GPS fix, home, estimator; the status says what is still missing, and a "
              "refusal names it")


SIGNING_HELP = ("MAVLink 2 signing key file (64 hex digits, mode 0600; create one with: companion signing-key new "
                "FILE): sign every message sent, refuse unsigned or wrongly signed telemetry (pymavlink backend only)")


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not v >= 0.0:
        raise argparse.ArgumentTypeError(f"{text!r}: seconds must be >= 0")
    return v


FENCE_HELP = ("the obstacles and the fence are the autopilot's fence (downloaded: exclusion circles and polygons "
              "as obstacles, the inclusion circle or polygon as the fence about home), not the mission file's")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="companion", description="flowpilot companion: velocity-field guidance over MAVLink")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="fly a mission's follow phase offline against the plant")
    s.add_argument("mission", help="mission YAML file")
    s.add_argument("--fidelity", choices=("paper", "autopilot"),
                   help="paper (default): torques straight into the body; autopilot: attitude setpoints through an "
                        "emulated ArduCopter (or PX4) attitude loop; default: the mission's simulation: section, else paper")
    s.add_argument("--autopilot", choices=("ardupilot", "px4", "legacy"),
                   help="the emulated autopilot in autopilot fidelity (default: the mission's, else ardupilot)")
    s.add_argument("--saturators", type=int, choices=(3, 4), help="override the mission's nested-saturation order")
    s.add_argument("--duration", type=float, metavar="S",
                   help="fly S seconds instead of the mission's end condition (without it a flight stops at its time "
                        "cap, 2 x the nominal duration + 30 s)")
    s.add_argument("--field", choices=("default", "published"), help="override the mission's field options")
    s.add_argument("--law", choices=("default", "published"),
                   help="published: the paper's law exactly (no disturbance observer, recovery bounds or lean "
                        "reserve); default: the mission's")
    s.add_argument("--wind", type=_wind_arg, nargs="+", metavar="N,E,D[,GUST_STD]",
                   help="steady wind NED m/s (toward), optional gust standard deviation m/s, as flowpilot-sim's "
                        "(N E D also accepted)")
    s.add_argument("--gust-std", type=float, metavar="M_S", help="gust standard deviation per axis, m/s")
    s.add_argument("--gust-time-constant", type=float, metavar="S", help="gust correlation time, s (default 3)")
    s.add_argument("--sensor-noise", type=_noise_arg, metavar="POS,VEL,ATT,RATE",
                   help="measurement noise std: m, m/s, rad, rad/s (default none)")
    s.add_argument("--seed", type=int, help="seed of the gusts and the sensor noise (default: the mission's, else 0)")
    s.add_argument("--report", metavar="FILE.json", help="write the JSON report")
    s.add_argument("--plot", metavar="DIR", help="write the figures into DIR")
    s.add_argument("--log", metavar="FILE.csv", help="write the controller log")
    s.set_defaults(func=cmd_simulate)

    k = sub.add_parser("campaign", help="fly many randomized offline flights of a spec (layouts or your site)")
    k.add_argument("spec", help="campaign spec YAML (see missions/campaign_random.yaml, missions/campaign_site.yaml)")
    k.add_argument("--out", default="out/campaign", metavar="DIR",
                   help="JSONL, summary, plots, failures/ (default out/campaign)")
    k.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: all cores)")
    k.add_argument("--scheduler", metavar="ADDRESS", help="run on the Dask cluster at ADDRESS (tcp://host:8786)")
    k.add_argument("--flights", type=int, metavar="N", help="override the spec's number of flights")
    k.add_argument("--seed", type=int, metavar="N", help="override the spec's seed")
    k.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    k.set_defaults(func=cmd_campaign)

    c = sub.add_parser("check", help="validate a mission file (and, with --connect, against the vehicle)")
    c.add_argument("mission")
    c.add_argument("--connect", metavar="URL", help="also check against the vehicle: home, position, fence, parameters")
    c.add_argument("--backend", choices=("pymavlink", "mavsdk"), default="pymavlink")
    c.add_argument("--timeout", type=float, default=30.0, metavar="S", help="wait this long for the autopilot")
    c.add_argument("--ready-timeout", type=_seconds, default=READY_TIMEOUT_S, metavar="S", help=READY_HELP)
    c.add_argument("--signing-key", metavar="FILE", help=SIGNING_HELP)
    c.add_argument("--obstacles-from-fence", action="store_true", help=FENCE_HELP)
    c.set_defaults(func=cmd_check)

    f = sub.add_parser("fly", help="fly a mission over MAVLink")
    f.add_argument("mission", help="mission YAML file")
    f.add_argument("--connect", required=True, metavar="URL",
                   help="autopilot connection: udpin:0.0.0.0:14550, tcp:127.0.0.1:5760, /dev/ttyAMA0,921600")
    f.add_argument("--backend", choices=("pymavlink", "mavsdk"), default="pymavlink")
    f.add_argument("--arm", action="store_true", help="arm the vehicle (only with --takeoff; default: the pilot arms)")
    f.add_argument("--takeoff", action="store_true", help="select GUIDED and take off to the mission altitude")
    f.add_argument("--log-dir", default="logs", metavar="DIR", help="tlog, CSV log and progress (default logs/)")
    f.add_argument("--report", metavar="FILE.json", help="write the JSON report (as simulate's)")
    f.add_argument("--plot", metavar="DIR", help="write the figures of the flight into DIR")
    f.add_argument("--timeout", type=float, default=30.0, metavar="S", help="wait this long for the autopilot's heartbeat")
    f.add_argument("--ready-timeout", type=_seconds, default=READY_TIMEOUT_S, metavar="S", help=READY_HELP)
    f.add_argument("--handback-timeout", type=_seconds, default=HANDBACK_TIMEOUT_S, metavar="S",
                   help="after a stand-down (the pilot took over) or a failsafe, wait this long for the pilot to "
                        "select GUIDED/OFFBOARD again, then exit leaving the vehicle in the mode it is in "
                        f"(default {HANDBACK_TIMEOUT_S:g}; 0: exit at once; inf: wait for ever). The companion "
                        "also exits as soon as the vehicle is disarmed (landed) while it waits")
    f.add_argument("--signing-key", metavar="FILE", help=SIGNING_HELP)
    f.add_argument("--watch-obstacles", action="store_true",
                   help="in flight, apply edits of the obstacles (mission file's obstacles: or its obstacle file): "
                        "validated by the loader, refused with file:line, the old set kept (default: off)")
    f.add_argument("--obstacles-from-fence", action="store_true", help=FENCE_HELP + "; a change of the fence in "
                   "flight is applied at the next sample (a change that cannot be flown is refused, logged)")
    f.add_argument("--fence-poll", type=_seconds, default=2.0, metavar="S",
                   help="with --obstacles-from-fence: download the fence this often to notice a change (default 2)")
    f.add_argument("-q", "--quiet", action="store_true", help="no live status line")
    f.set_defaults(func=cmd_fly)

    g = sub.add_parser("signing-key", help="MAVLink 2 signing keys")
    gs = g.add_subparsers(dest="action", required=True)
    gn = gs.add_parser("new", help="write a new random key into FILE (mode 0600; never overwrites)")
    gn.add_argument("file", metavar="FILE")
    gn.set_defaults(func=cmd_signing_key)

    d = sub.add_parser("demo", help="start the simulator and fly a mission against it over UDP")
    d.add_argument("mission", nargs="?", default="missions/paper_obstacles.yaml")
    d.add_argument("--speed", type=float, default=4.0, help="simulated time per wall time (default 4)")
    d.add_argument("--out", default="out/demo", metavar="DIR", help="report, figures, logs (default out/demo)")
    d.set_defaults(func=cmd_demo)

    e = sub.add_parser("export-plan", help="write a mission's obstacles and fence as a QGroundControl .plan")
    e.add_argument("mission", help="mission YAML file")
    e.add_argument("-o", "--output", metavar="FILE.plan", help="write to FILE.plan (default: standard output)")
    e.add_argument("--home", type=_home_arg, metavar="LAT,LON[,ALT]",
                   help="the home of a mission that has none (a plan is in latitude/longitude)")
    e.set_defaults(func=cmd_export_plan)

    n = sub.add_parser("fence", help="the autopilot's own fence: write a mission's obstacles and fence to it, or read it")
    ns = n.add_subparsers(dest="fence_command", required=True)
    nu = ns.add_parser("upload", help="write the mission's obstacles as exclusion circles and its fence as the "
                                      "inclusion circle about home, then read them back and compare")
    nu.add_argument("mission", help="mission YAML file")
    nd = ns.add_parser("download", help="read the autopilot's fence into a QGroundControl .plan")
    nd.add_argument("-o", "--output", metavar="FILE.plan", help="write to FILE.plan (default: standard output)")
    for q in (nu, nd):
        q.add_argument("--connect", required=True, metavar="URL", help="the autopilot's MAVLink connection")
        q.add_argument("--timeout", type=float, default=30.0, metavar="S", help="wait this long for the autopilot")
        q.add_argument("--signing-key", metavar="FILE", help=SIGNING_HELP)
        q.set_defaults(func=cmd_fence)

    j = sub.add_parser("schema", help="print the JSON Schema of mission files (or of obstacle files)")
    j.add_argument("--obstacles", action="store_true", help="the schema of obstacle files")
    j.set_defaults(func=cmd_schema)

    p = sub.add_parser("plot", help="draw the figures of a flight log")
    p.add_argument("log", help="a flowpilot CSV log")
    p.add_argument("--out", metavar="DIR", help="directory for the figures (default: next to the log)")
    p.set_defaults(func=cmd_plot)
    return parser


def main(argv: list[str] | None = None) -> int:
    if hasattr(signal, "SIGPIPE"):
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # `companion ... | head` ends quietly
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
