"""Real autopilots for the integration tests: ArduCopter 4.5.6 SITL and PX4 1.15.4 SITL (SIH).

The binaries live in ``../shared/sitl/`` (see its README); where that folder is absent, as on a
user's machine, every test that needs them is skipped.  Each autopilot runs in a fresh
``tempfile.mkdtemp()`` folder (it writes its parameters, logs and eeprom there), in its own
process group, and :func:`arducopter` / :func:`px4` stop the whole group when their block ends,
whatever happened in it; the console output is copied into ``keep_dir`` first, so a failing test
leaves it beside its own files.

ArduCopter: one process per test, any number at once (each on its own UDP port and instance).
PX4: its ports are fixed (the onboard link to 127.0.0.1:14540, the ground link to 14550, its own
local ports below), so one PX4 at a time on the machine: :func:`px4` takes an exclusive file lock
for the block, waits for the ports to be free, and removes the server socket PX4 leaves in the
temp folder (``px4-sock-0``) when it has stopped.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from companion.app.flightlog import read_flight_log
from companion.mission import Mission
from tests.harness import ROOT, fly, free_port, short_mission

SITL_DIR = ROOT.parent / "shared" / "sitl"
ARDUCOPTER_DIR = SITL_DIR / "ardupilot-4.5.6"
PX4_DIR = SITL_DIR / "px4-1.15.4"

# PX4 SITL instance 0: the onboard (companion) link is sent to 14540; PX4 binds these itself
PX4_COMPANION_PORT = 14540
PX4_OWN_UDP_PORTS = (18570, 14580, 14280, 13030, 19450)
PX4_SERVER_SOCKET = "px4-sock-0"
PX4_LOCK_NAME = "flowpilot-px4-sitl.lock"
# ArduCopter SITL instance N listens for RC input on UDP 5501 + 10 N
ARDUCOPTER_RC_PORT_BASE = 5501

# SITL flights that another flight in every run covers (a mission flown on the other autopilot or
# with the other backend, or one whose scene another mission contains) run only with
# FLOWPILOT_SITL_ALL=1, to keep CI within its time
ALL_ONLY = pytest.mark.skipif(not os.environ.get("FLOWPILOT_SITL_ALL"),
                              reason="set FLOWPILOT_SITL_ALL=1 to fly it (kept out of CI's time)")

# The paper missions as CI flies them on the SITLs: each end replaced, so that a flight keeps the
# take-off, the hand-over and the scene (the approach past paper_obstacles' three obstacles ends
# after about 18 s of following; paper_experiment's head-on dodge is over after about 8 s, then the
# landing) and leaves the rest of its laps to FLOWPILOT_SITL_ALL=1
SHORT_END = {
    "paper_circle": "end:\n  time_s: 20\n  action: hold",
    "paper_obstacles": "end:\n  time_s: 20\n  action: hold",
    "paper_experiment": "end:\n  time_s: 15\n  action: land",
}


def paper_mission_file(name: str, tmp: Path, whole: bool = False) -> Path:
    """The shipped paper mission `name`, shortened (SHORT_END) unless `whole` is asked for and
    FLOWPILOT_SITL_ALL is set."""
    source = ROOT / "missions" / f"{name}.yaml"
    if whole and os.environ.get("FLOWPILOT_SITL_ALL"):
        return source
    return short_mission(tmp, source, end=SHORT_END[name])


@dataclass(frozen=True)
class Home:
    """Where the simulated vehicle starts: WGS-84 latitude and longitude (degrees), altitude above
    mean sea level (metres) and heading (degrees from north)."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float = 0.0


@dataclass
class Sitl:
    """A running autopilot: its process (the leader of its group), its folder and console log,
    and the URL the companion connects to."""

    name: str
    proc: subprocess.Popen
    workdir: Path
    console: Path
    connect: str

    def console_tail(self, lines: int = 40) -> str:
        try:
            return "\n".join(self.console.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""

    def alive(self) -> bool:
        return self.proc.poll() is None


def require(path: Path) -> None:
    """Skip the calling test when a SITL binary is not there."""
    if not path.exists():
        pytest.skip(f"{path} is absent: the real-autopilot tests need ../shared/sitl/ (see its README)")


def _start(name: str, cmd: list[str], workdir: Path, env: dict, connect: str) -> Sitl:
    console = workdir / f"{name}.out"
    with open(console, "w") as out:
        proc = subprocess.Popen(cmd, cwd=workdir, env=env, stdin=subprocess.DEVNULL, stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True)
    return Sitl(name, proc, workdir, console, connect)


def stop_group(proc: subprocess.Popen, timeout_s: float = 5.0) -> None:
    """SIGTERM to the process group the SITL leads, then SIGKILL to whatever is left of it."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            continue
        # the leader is gone; make sure nothing it started lingers in the group
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        break
    if proc.poll() is None:
        proc.wait()


def _finish(sitl: Sitl, keep_dir: Path | None) -> None:
    """Stop it, keep its console (``sitl.console`` then names the copy) and remove its folder."""
    stop_group(sitl.proc)
    if keep_dir is not None:
        keep_dir.mkdir(parents=True, exist_ok=True)
        try:
            sitl.console = Path(shutil.copy(sitl.console, keep_dir / sitl.console.name))
        except OSError:
            pass
    shutil.rmtree(sitl.workdir, ignore_errors=True)


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


# --- ArduCopter ---------------------------------------------------------------------------------

def _arducopter_instance() -> int:
    for instance in range(32):
        if _udp_free(ARDUCOPTER_RC_PORT_BASE + 10 * instance):
            return instance
    raise RuntimeError("no free ArduCopter SITL instance (UDP 5501 + 10 N all taken)")


@contextmanager
def arducopter(speedup: float = 1.0, home: Home | None = None, params: dict[str, float] | None = None,
               keep_dir: Path | None = None):
    """ArduCopter 4.5.6 SITL (``--model quad``) with ArduPilot's default copter parameters plus
    ``params``, wiped (``-w``), sending its MAVLink (serial 0) to a free UDP port on 127.0.0.1:
    the companion connects with ``Sitl.connect`` (``udpin:127.0.0.1:PORT``).  Nothing is waited
    for: the block starts with the autopilot booting, as a companion starts with its vehicle."""
    binary = ARDUCOPTER_DIR / "arducopter"
    require(binary)
    workdir = Path(tempfile.mkdtemp(prefix="flowpilot-arducopter-"))
    defaults = [str(ARDUCOPTER_DIR / "copter.parm")]
    if params:
        extra = workdir / "extra.parm"
        extra.write_text("".join(f"{name} {value:g}\n" for name, value in params.items()))
        defaults.append(str(extra))
    port = free_port()
    cmd = [str(binary), "--model", "quad", "--speedup", f"{speedup:g}", "--defaults", ",".join(defaults),
           f"-I{_arducopter_instance()}", "-w", "--serial0", f"udpclient:127.0.0.1:{port}",
           "--serial1", "none", "--serial2", "none"]
    if home is not None:
        cmd += ["--home", f"{home.lat_deg},{home.lon_deg},{home.alt_m:g},{home.heading_deg:g}"]
    sitl = _start("arducopter", cmd, workdir, dict(os.environ), f"udpin:127.0.0.1:{port}")
    try:
        yield sitl
    finally:
        _finish(sitl, keep_dir)


# --- PX4 ------------------------------------------------------------------------------------------

def _px4_bin(workdir: Path) -> Path:
    """A bin folder of real links: ``px4`` to the binary, every ``px4-COMMAND`` to ``px4`` (PX4's
    start-up script runs its commands as those clients; a copy that keeps the links as plain files
    cannot run them), ``px4-alias.sh`` to the original."""
    source = PX4_DIR / "bin"
    bin_dir = workdir / "bin"
    bin_dir.mkdir()
    (bin_dir / "px4").symlink_to(source / "px4")
    for entry in source.iterdir():
        if entry.name == "px4":
            continue
        if entry.name.startswith("px4-") and not entry.name.endswith(".sh"):
            (bin_dir / entry.name).symlink_to("px4")
        else:
            (bin_dir / entry.name).symlink_to(entry)
    return bin_dir


def _px4_params_dir(workdir: Path, home: Home | None) -> Path:
    """PX4's start-up script sources ``px4-rc.params`` from the PATH before it starts the
    simulator: the SIH home goes there.  In PX4 1.15 SIH_LOC_LAT0 and SIH_LOC_LON0 are integers
    in 1e-7 degree (a value in degrees is truncated to whole degrees), SIH_LOC_H0 metres AMSL."""
    rc_dir = workdir / "rc"
    rc_dir.mkdir()
    lines = ["#!/bin/sh"]
    if home is not None:
        lines += [f"param set SIH_LOC_LAT0 {round(home.lat_deg * 1e7)}",
                  f"param set SIH_LOC_LON0 {round(home.lon_deg * 1e7)}",
                  f"param set SIH_LOC_H0 {home.alt_m:g}"]
    (rc_dir / "px4-rc.params").write_text("\n".join(lines) + "\n")
    return rc_dir


def _server_sockets() -> list[Path]:
    return sorted({Path(tempfile.gettempdir()) / PX4_SERVER_SOCKET, Path("/tmp") / PX4_SERVER_SOCKET})


def _px4_running() -> bool:
    """Another PX4 instance 0 answers on its server socket."""
    for path in _server_sockets():
        if not path.exists():
            continue
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            try:
                s.connect(str(path))
                return True
            except OSError:
                pass
    return False


def _remove_server_socket() -> None:
    for path in _server_sockets():
        try:
            path.unlink()
        except OSError:
            pass


def _wait_for_px4_ports(timeout_s: float) -> None:
    ports = (PX4_COMPANION_PORT, *PX4_OWN_UDP_PORTS)
    deadline = time.monotonic() + timeout_s
    while True:
        running = _px4_running()
        busy = [p for p in ports if not _udp_free(p)]
        if not running and not busy:
            return
        if time.monotonic() > deadline:
            pytest.fail(f"PX4 SITL cannot start: {'another PX4 is running; ' if running else ''}"
                        f"UDP ports busy: {busy} (PX4's ports are fixed: one PX4 at a time)")
        time.sleep(0.5)


@contextmanager
def _px4_lock():
    path = Path(tempfile.gettempdir()) / PX4_LOCK_NAME
    with open(path, "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


@contextmanager
def px4(speed_factor: float = 1.0, home: Home | None = None, keep_dir: Path | None = None,
        port_wait_s: float = 60.0):
    """PX4 1.15.4 SITL with SIH physics (airframe 10040, ``sihsim_quadx``), its clock at
    ``speed_factor`` times real time (PX4_SIM_SPEED_FACTOR: SIH runs in lockstep with PX4's
    modules), started at ``home`` (else SIH's default, 45.467 N 73.758 W; PX4_HOME_* only set the
    latitude and longitude, so all three SIH_LOC_* are set before the simulator starts).  The
    companion connects with ``udpin:127.0.0.1:14540``.  One at a time on the machine."""
    binary = PX4_DIR / "bin" / "px4"
    require(binary)
    with _px4_lock():
        _wait_for_px4_ports(port_wait_s)
        _remove_server_socket()  # a stale one from a PX4 that was killed
        workdir = Path(tempfile.mkdtemp(prefix="flowpilot-px4-"))
        bin_dir = _px4_bin(workdir)
        rc_dir = _px4_params_dir(workdir, home)
        env = dict(os.environ)
        env.update(PATH=f"{bin_dir}:{rc_dir}:{env.get('PATH', '/usr/bin:/bin')}", PX4_SYS_AUTOSTART="10040",
                   PX4_SIMULATOR="sihsim", PX4_SIM_MODEL="sihsim_quadx")
        if speed_factor != 1.0:
            env["PX4_SIM_SPEED_FACTOR"] = f"{speed_factor:g}"
        cmd = [str(bin_dir / "px4"), "-d", str(PX4_DIR / "etc")]
        if shutil.which("stdbuf"):
            cmd = ["stdbuf", "-oL", "-eL", *cmd]  # its console line by line, as it happens
        sitl = _start("px4", cmd, workdir, env,
                      f"udpin:127.0.0.1:{PX4_COMPANION_PORT}")
        try:
            yield sitl
        finally:
            _finish(sitl, keep_dir)
            _remove_server_socket()


# --- flights ------------------------------------------------------------------------------------

def mission_home(mission: Mission) -> Home | None:
    """The mission's home as the SITL's start (facing the mission's yaw), or None when the mission
    has none (then it flies from wherever the vehicle's home is)."""
    if mission.home is None:
        return None
    return Home(mission.home.lat_deg, mission.home.lon_deg, mission.home.alt_m, mission.yaw_deg % 360.0)


def fly_mission(sitl: Sitl, mission_path: Path, tmp: Path, backend: str = "pymavlink",
                timeout_s: float = 240.0) -> tuple[int, dict, str]:
    """``companion fly MISSION --connect URL --arm --takeoff --backend B --handback-timeout 0``
    against the SITL, to its end; (exit code, report, output).  No pilot is at hand to select
    GUIDED/OFFBOARD again, so after a failsafe or a stand-down the companion exits at once."""
    return fly(mission_path, sitl.connect, tmp, "--arm", "--takeoff", "--backend", backend, "--handback-timeout", "0",
               timeout_s=timeout_s)


def _tail(text: str, lines: int = 30) -> str:
    return "\n".join(text.splitlines()[-lines:])


# the attitude loop's overshoot over a tilt setpoint (PX4 SIH: 7 % on a pitch step; see the README's
# calibration table): the vehicle may lean this much beyond the mission's lean limit, the setpoints never
TILT_OVERSHOOT = 0.10


def setpoint_tilt_deg(log_path: Path) -> np.ndarray:
    """Tilt of every attitude setpoint of a flight's CSV log (degrees): the angle between the
    setpoint's body z axis and the vertical, from the quaternion's x and y."""
    columns = read_flight_log(log_path).columns
    qx, qy = np.asarray(columns["sp_qx"], dtype=float), np.asarray(columns["sp_qy"], dtype=float)
    return np.degrees(np.arccos(np.clip(1.0 - 2.0 * (qx ** 2 + qy ** 2), -1.0, 1.0)))


def assert_mission_flown(rc: int, report: dict, output: str, sitl: Sitl, mission: Mission, speed_factor: float) -> None:
    """A paper mission flown as it must be on a real autopilot: completed (the mission's end
    reached and its end action done), no failsafe, no collision, no setpoint beyond the mission's
    lean limit and the vehicle within it (plus the attitude loop's overshoot), one setpoint per
    telemetry sample, and every setpoint sent within one control period of vehicle time of its
    sample (else a run at ``speed_factor`` times real time says nothing about a real-time one)."""
    context = (f"\n--- companion output (end) ---\n{_tail(output)}"
               f"\n--- {sitl.name} console (end) ---\n{sitl.console_tail()}")
    assert report.get("status") == "completed", (
        f"status {report.get('status')!r} in phase {report.get('phase')!r}; refused: {report.get('refused')!r}; "
        f"failsafes: {report.get('failsafes')!r}{context}")
    assert rc == 0, f"companion exit code {rc}{context}"
    assert report["failsafes"] == [], f"failsafes tripped: {report['failsafes']}{context}"
    assert report["collided"] is False, f"collided: min clearance {report.get('min_clearance_m')} m{context}"
    lean_deg = mission.limits.angle_max_deg
    commanded = setpoint_tilt_deg(Path(report["log"]))
    assert len(commanded) == report["ticks"] and commanded.max() <= lean_deg + 0.01, (
        f"a setpoint tilted {commanded.max():.2f} deg, beyond the lean limit {lean_deg:g}{context}")
    assert report["max_tilt_deg"] < lean_deg * (1.0 + TILT_OVERSHOOT), (
        f"the vehicle tilted {report['max_tilt_deg']:.1f} deg (setpoints at most {commanded.max():.1f}), lean "
        f"limit {lean_deg:g}{context}")
    rate_hz = mission.control_rate_hz
    assert report["ticks"] >= 0.8 * rate_hz * report["duration_s"], (
        f"{report['ticks']} setpoints in {report['duration_s']:.1f} s of vehicle time: the loop ran below "
        f"the telemetry rate ({rate_hz:g} Hz); skipped: {report.get('samples_skipped')}{context}")
    age = report.get("sample_age_ms") or {}
    p99_ms = (age.get("since_received") or {}).get("p99")
    assert p99_ms is not None, f"the report gives no sample age{context}"
    assert p99_ms * speed_factor <= 1000.0 / rate_hz, (
        f"setpoints left {p99_ms:.2f} ms (p99, wall) after their samples, {p99_ms * speed_factor:.1f} ms of "
        f"vehicle time at {speed_factor:g}x: more than one control period; the companion did not keep up{context}")
