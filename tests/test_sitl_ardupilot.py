"""The paper missions flown against a real ArduCopter: ArduCopter 4.5.6 SITL from ``../shared/sitl/``.

Each test boots the SITL and starts ``companion fly MISSION --arm --takeoff`` at the same moment,
as a companion computer boots with its vehicle: the companion waits for the EKF (LOCAL_POSITION_NED
only after about 40 s of vehicle time), selects GUIDED, arms, takes off, flies the mission and
does its end action.  CI flies ``paper_experiment`` shortened (:func:`tests.sitl.paper_mission_file`:
15 s then the landing, its head-on dodge); FLOWPILOT_SITL_ALL=1 flies all three whole.  Asserted
(:func:`tests.sitl.assert_mission_flown`): completed, no failsafe, no collision, no setpoint beyond the mission's lean limit and the vehicle within it (plus 10 % of
attitude-loop overshoot), the loop at the telemetry rate, every setpoint within one control
period of vehicle time of its sample.

GUID_OPTIONS 8 (an extra parameter file), so that SET_ATTITUDE_TARGET's thrust is thrust and the
paper's altitude law is flown.  ``paper_experiment`` has a home (Mexico City, 2240 m): the SITL
starts there (``--home``); the other two fly from ArduPilot's default site.

Speed: real time (``--speedup 1``).  At 5 the SITL
delivers about a third of its telemetry frames in bursts (two LOCAL_POSITION_NED well under 1 ms
apart, seen by a bare pymavlink listener), so the companion, which answers the newest sample and
skips an older one still waiting, answered only 60-65 % of the samples (the loop at 32-34 Hz of
vehicle time) even on an idle machine.  At 10 the vehicle tilted to 26 deg on the circle against
6 deg.  At 3 and at 2 the flights are faithful on an idle machine (p99 2.2-2.4 ms of wall time from
a sample to its setpoint at 3x), but in clean-clone runs of the suite the host took 10-34 % of the
two cores (steal time in /proc/stat) while they flew, and the companion's p99 rose to 8.2-8.8 ms
of wall time at 3x (26 ms of vehicle time, beyond the 20 ms period) and to 10.4 ms at 2x (20.7 ms).
A stalled core delays the companion by the stall times the speed-up, so only real time leaves the
whole period to it.  The assertions on the loop rate and the sample age reject a run that does not
keep up.  Skipped where ``../shared/sitl/`` is absent.
"""

from __future__ import annotations

import pytest

from companion.mission import load_mission
from tests import sitl

SPEEDUP = 1.0
FLY_TIMEOUT_S = 200.0  # the ready wait (120 s) plus the flight, with room for a busy machine

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(300)]


# Every run: paper_experiment (the head-on dodge, the landing, a home at 2240 m).  With
# FLOWPILOT_SITL_ALL=1 (sitl.ALL_ONLY) also paper_circle and paper_obstacles, whose scenes PX4 SITL
# flies in every run (tests/test_sitl_px4.py)
@pytest.mark.parametrize("name", [pytest.param("paper_circle", marks=sitl.ALL_ONLY),
                                  pytest.param("paper_obstacles", marks=sitl.ALL_ONLY), "paper_experiment"])
def test_paper_mission_on_arducopter_sitl(name, tmp_path):
    sitl.require(sitl.ARDUCOPTER_DIR / "arducopter")
    mission_path = sitl.paper_mission_file(name, tmp_path, whole=True)
    mission = load_mission(mission_path)
    with sitl.arducopter(speedup=SPEEDUP, home=sitl.mission_home(mission), params={"GUID_OPTIONS": 8},
                         keep_dir=tmp_path) as autopilot:
        rc, report, output = sitl.fly_mission(autopilot, mission_path, tmp_path, timeout_s=FLY_TIMEOUT_S)
    sitl.assert_mission_flown(rc, report, output, autopilot, mission, SPEEDUP)  # its console complete
    assert report["backend"] == "pymavlink" and report["mission"] == name
