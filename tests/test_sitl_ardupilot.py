"""The paper missions flown against a real ArduCopter: ArduCopter 4.5.6 SITL from ``../shared/sitl/``.

Each test boots the SITL and starts ``companion fly MISSION --arm --takeoff`` at the same moment,
as a companion computer boots with its vehicle: the companion waits for the EKF (LOCAL_POSITION_NED
only after about 40 s of vehicle time), selects GUIDED, arms, takes off, flies the mission and
does its end action.  CI flies each shortened (:func:`tests.sitl.paper_mission_file`: 20 s of
following for ``paper_obstacles``, past its three obstacles, and 15 s then the landing for
``paper_experiment``, its head-on dodge); FLOWPILOT_SITL_ALL=1 flies them whole.  Asserted (:func:`tests.sitl.assert_mission_flown`): completed, no failsafe,
no collision, no setpoint beyond the mission's lean limit and the vehicle within it (plus 10 % of
attitude-loop overshoot), the loop at the telemetry rate, every setpoint within one control
period of vehicle time of its sample.

GUID_OPTIONS 8 (an extra parameter file), so that SET_ATTITUDE_TARGET's thrust is thrust and the
paper's altitude law is flown.  ``paper_experiment`` has a home (Mexico City, 2240 m): the SITL
starts there (``--home``); the other two fly from ArduPilot's default site.

Speed: ``--speedup 2``.  At 5 the SITL
delivers about a third of its telemetry frames in bursts (two LOCAL_POSITION_NED well under 1 ms
apart, seen by a bare pymavlink listener), so the companion, which answers the newest sample and
skips an older one still waiting, answered only 60-65 % of the samples (the loop at 32-34 Hz of
vehicle time) even on an idle machine.  At 10 the vehicle tilted to 26 deg on the circle against
6 deg.  At 3 the flights are faithful on an idle machine (p99 2.2-2.4 ms of wall time from a
sample to its setpoint, 7 ms of vehicle time), but run straight after the rest of the suite, on
the same two cores, the companion's p99 rose to 8.2-8.8 ms of wall time (26 ms of vehicle time at
3x, beyond the 20 ms period) with no other process left running: the machine itself was slower
for minutes after the load.  At 2 the same wall time is 17-18 ms of vehicle time.
The assertions on the loop rate
and the sample age reject a run that does not keep up.  Skipped where ``../shared/sitl/`` is
absent.
"""

from __future__ import annotations

import pytest

from companion.mission import load_mission
from tests import sitl

SPEEDUP = 2.0
FLY_TIMEOUT_S = 200.0  # the ready wait (120 s) plus the flight, with room for a busy machine

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(300)]


# paper_circle's circle is in paper_obstacles too: it is flown with FLOWPILOT_SITL_ALL=1 (sitl.ALL_ONLY)
@pytest.mark.parametrize("name", [pytest.param("paper_circle", marks=sitl.ALL_ONLY), "paper_obstacles",
                                  "paper_experiment"])
def test_paper_mission_on_arducopter_sitl(name, tmp_path):
    sitl.require(sitl.ARDUCOPTER_DIR / "arducopter")
    mission_path = sitl.paper_mission_file(name, tmp_path, whole=True)
    mission = load_mission(mission_path)
    with sitl.arducopter(speedup=SPEEDUP, home=sitl.mission_home(mission), params={"GUID_OPTIONS": 8},
                         keep_dir=tmp_path) as autopilot:
        rc, report, output = sitl.fly_mission(autopilot, mission_path, tmp_path, timeout_s=FLY_TIMEOUT_S)
    sitl.assert_mission_flown(rc, report, output, autopilot, mission, SPEEDUP)  # its console complete
    assert report["backend"] == "pymavlink" and report["mission"] == name
