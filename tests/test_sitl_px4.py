"""The paper missions flown against a real PX4: PX4 1.15.4 SITL with SIH physics from ``../shared/sitl/``,
with both backends (pymavlink and MAVSDK).

Each test boots PX4 (airframe 10040, SIH's 1 kg quadrotor X) and starts ``companion fly MISSION
--arm --takeoff --backend B`` at the same moment, as a companion computer boots with its vehicle:
the companion waits for the estimator (ATTITUDE_QUATERNION only after about 34 s of vehicle time,
while it aligns) and for PX4 to accept arming (its pre-arm checks pass a few seconds later), arms,
takes off (NAV_TAKEOFF; in OFFBOARD when PX4 holds the vehicle on the ground in TAKEOFF, which SIH
does about one flight in four), streams setpoints, selects OFFBOARD, flies the whole mission
and does its end action.  Asserted as on ArduCopter
(:func:`tests.sitl.assert_mission_flown`): completed, no failsafe, no collision, no setpoint
beyond the lean limit and the vehicle within it plus 10 %, the loop at the telemetry rate, every
setpoint within one control period of vehicle time of its sample.

``paper_experiment`` has a home (Mexico City, 2240 m): SIH starts there (SIH_LOC_LAT0, _LON0,
_H0); the other two fly from SIH's default site (45.467 N, 73.758 W).

Both backends fly the missions shortened (:func:`tests.sitl.paper_mission_file`, as on
ArduCopter), to keep CI within its time; the pymavlink backend flies them whole with
FLOWPILOT_SITL_ALL=1: 20 s of following instead of 60 (``paper_circle``, ``paper_obstacles``: the
take-off, OFFBOARD and the approach past the three obstacles, which ends after about 18 s, are all
in it), 15 s instead of two laps (``paper_experiment``: the head-on dodge, which is over after
about 8 s, and the landing).

Speed: real time (PX4_SIM_SPEED_FACTOR 1), so a flight takes 80-100 s.  At 2 (SIH runs in
lockstep with PX4's modules, and PX4's own timeouts follow its clock) the flights are faithful on
an idle machine, but in a clean-clone run of the suite the host took 14-43 % of the two cores
(steal time in /proc/stat) while they flew, and the companion's p99 from a sample to its setpoint
was 14.5-15 ms of wall time, 29-30 ms of vehicle time, beyond the 20 ms period (the ArduCopter
flights just before, at 2x with less steal, 2.3-2.4 ms).  At 3 and 4 the MAVSDK backend fell behind on two
cores (at 3: 17 % of the samples superseded before they were answered, p99 22 ms of wall time,
65 ms of vehicle time; at 4: MAVSDK dropped telemetry callbacks and PX4's offboard-loss failsafe
took over).  PX4's UDP ports are fixed, so these tests hold a machine-wide lock
(:func:`tests.sitl.px4`) and run one at a time.  Skipped where ``../shared/sitl/`` is absent.
"""

from __future__ import annotations


import pytest

from companion.mission import load_mission
from tests import sitl

SPEED_FACTOR = 1.0
FLY_TIMEOUT_S = 240.0  # the ready wait (120 s) plus the flight, with room for a busy machine

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(420)]

# Every run: paper_obstacles with the pymavlink backend (the circle and the obstacles) and
# paper_circle with the MAVSDK backend.  With FLOWPILOT_SITL_ALL=1 (sitl.ALL_ONLY) the other four:
# paper_experiment's head-on scene is flown on ArduCopter SITL in every run.
@pytest.mark.parametrize("name, backend", [
    pytest.param("paper_circle", "pymavlink", marks=sitl.ALL_ONLY),
    ("paper_obstacles", "pymavlink"),
    pytest.param("paper_experiment", "pymavlink", marks=sitl.ALL_ONLY),
    ("paper_circle", "mavsdk"),
    pytest.param("paper_obstacles", "mavsdk", marks=sitl.ALL_ONLY),
    pytest.param("paper_experiment", "mavsdk", marks=sitl.ALL_ONLY),
])
def test_paper_mission_on_px4_sitl(name, backend, tmp_path):
    sitl.require(sitl.PX4_DIR / "bin" / "px4")
    mission_path = sitl.paper_mission_file(name, tmp_path, whole=backend == "pymavlink")
    mission = load_mission(mission_path)
    with sitl.px4(speed_factor=SPEED_FACTOR, home=sitl.mission_home(mission), keep_dir=tmp_path) as autopilot:
        rc, report, output = sitl.fly_mission(autopilot, mission_path, tmp_path, backend=backend,
                                              timeout_s=FLY_TIMEOUT_S)
    sitl.assert_mission_flown(rc, report, output, autopilot, mission, SPEED_FACTOR)  # its console complete
    assert report["backend"] == backend and report["mission"] == name
