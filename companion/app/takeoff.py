"""``--arm --takeoff``: the companion selects GUIDED (ArduCopter), arms, takes off to the mission
altitude and, on PX4, streams a second of setpoints and selects OFFBOARD; then the flight follows.

A mixin of :class:`companion.app.flight.Flight`: it uses the flight's backend, ``pre``
(firmware), ``mission`` (altitude), ``phase`` and ``_move``, ``_wait_for``, ``_state``,
``_engage``, and sets ``status_reason`` and ``_takeoff_mode_set``.  Only ever run when the user
asked for it (``companion fly --arm --takeoff``).
"""

from __future__ import annotations

import asyncio
import logging
import time

from companion.app.phases import Ev, Phase
from companion.mavlink.session import Heartbeat

log = logging.getLogger("companion.fly")

TAKEOFF_TIMEOUT_S = 60.0
TAKEOFF_STALL_S = 15.0  # PX4: a take-off that has not left the ground by then is flown in OFFBOARD
TAKEOFF_LEFT_GROUND_M = 1.0
TAKEOFF_CLIMB_M_S = 1.0
SETPOINT_PERIOD_S = 0.05
ARM_RETRY_WINDOW_S = 30.0  # an arming refusal is retried this long (PX4 refuses while its checks settle)
ARM_RETRY_S = 1.0


class TakeoffMixin:
    """The take-off of :class:`companion.app.flight.Flight` (see the module docstring)."""

    def _takeoff_taken_over(self, hb: Heartbeat) -> bool:
        """A mode during the companion's take-off that the take-off itself did not select."""
        if not self._takeoff_mode_set:
            return False
        allowed = {"GUIDED"} if self.pre.firmware == "ardupilot" else {"TAKEOFF", "LOITER", "OFFBOARD"}
        return hb.mode not in allowed or not hb.armed and self.backend.status.in_air

    async def _arm(self) -> bool:
        """Arm, retrying a refusal every ``ARM_RETRY_S`` for ``ARM_RETRY_WINDOW_S``: an autopilot
        may refuse while its own checks settle although it reports itself ready (PX4 1.15 says
        "Resolve system health failures first" for a few seconds after its estimate arrives, and
        reports no pre-arm state in SYS_STATUS).  False when still refused, or when the take-off
        was ended meanwhile (the pilot took over, Ctrl-C)."""
        st = self.backend.status
        deadline = time.monotonic() + ARM_RETRY_WINDOW_S
        while True:
            if await self.backend.arm() or st.armed:
                return True
            if time.monotonic() >= deadline or self.phase is not Phase.TAKEOFF:
                return False
            log.warning("arming refused (%s): retrying for up to %.0f s more",
                        getattr(self.backend, "last_refusal", "") or "no reason given", deadline - time.monotonic())
            await self._wait_for(lambda: st.armed, ARM_RETRY_S, "waiting to arm again")
            if self.phase is not Phase.TAKEOFF:
                return False

    async def _arm_and_climb(self) -> bool:
        """Arm (with retries) and NAV_TAKEOFF to the mission's altitude, watching the climb."""
        st = self.backend.status
        alt = self.mission.altitude_m
        log.info("arming")
        if not st.armed and not await self._arm():
            if self.phase is Phase.TAKEOFF:
                reason = next((t for t in reversed(st.texts) if "PreArm" in t or "Arm" in t), "") or \
                    getattr(self.backend, "last_refusal", "") or "no reason given"
                self._move(Ev.TAKEOFF_FAILED, f"arming refused: {reason}")
                self.status_reason = f"arming refused for {ARM_RETRY_WINDOW_S:g} s: {reason}"
            return False
        log.info("taking off to %.1f m", alt)
        alerts_before, seen_armed = st.alerts, [st.armed]
        if not await self.backend.takeoff(alt):
            why = "; ".join(x for x in (getattr(self.backend, "last_refusal", ""),
                                        st.last_alert if st.alerts > alerts_before else "") if x)
            if getattr(self.backend, "last_attempts", 1) > 1:
                # a resend refused: the first try may have been carried out and its COMMAND_ACK
                # lost (ArduCopter refuses NAV_TAKEOFF once it is flying); the climb tells, and a
                # disarm or no climb ends it below.  (The vehicle was armed: its arming was
                # acknowledged; the heartbeats saying so may still wait in the event queue.)
                log.warning("take-off refused on a resend (%s): the first try's acknowledgement may have been "
                            "lost; watching the climb", why or "no reason given")
            else:
                self.status_reason = f"take-off refused{': ' + why if why else ''}"
                self._move(Ev.TAKEOFF_FAILED, self.status_reason)
                return False

        def takeoff_failed() -> str | None:
            """A disarm or an error text from the autopilot ends the take-off at once."""
            seen_armed[0] = seen_armed[0] or st.armed
            if seen_armed[0] and not st.armed:
                return "the vehicle disarmed during the take-off" + (f" ({st.last_alert})" if st.alerts > alerts_before else "")
            if st.alerts > alerts_before:
                return f"the autopilot reported: {st.last_alert}"
            return None

        # the climb is measured from where the vehicle stood: PX4's local z at rest is not home's
        # (it drifts by a metre or two while the vehicle waits), and the autopilot climbs from there
        ground_up_m = self._state(st.last_sample).pos_enu_m[2] if st.last_sample is not None else 0.0

        def climbed_m() -> float:
            return self._state(st.last_sample).pos_enu_m[2] - ground_up_m if st.last_sample is not None else 0.0

        def done() -> bool:
            return takeoff_failed() is not None or climbed_m() > 0.9 * alt

        deadline = time.monotonic() + TAKEOFF_TIMEOUT_S
        reached = await self._wait_for(done, TAKEOFF_STALL_S if self.pre.firmware == "px4" else TAKEOFF_TIMEOUT_S,
                                       "taking off")
        if not reached and self.phase is Phase.TAKEOFF and st.armed and climbed_m() < TAKEOFF_LEFT_GROUND_M:
            # PX4 1.15 (SIH) now and then accepts NAV_TAKEOFF, enters TAKEOFF and then holds the
            # vehicle at the height where it armed, motors near idle, for as long as one waits
            # (NAV_TAKEOFF sent again, or LOITER then NAV_TAKEOFF, does not start it); a climb in
            # OFFBOARD, velocity setpoints straight up, does
            log.warning("the vehicle has climbed %.1f m in the %.0f s since PX4 accepted the take-off (mode %s): "
                        "climbing in OFFBOARD at %.1f m/s instead", climbed_m(), TAKEOFF_STALL_S, st.mode,
                        TAKEOFF_CLIMB_M_S)
            reached = await self._climb_in_offboard(done, deadline)
        elif not reached and self.phase is Phase.TAKEOFF:
            reached = await self._wait_for(done, max(0.0, deadline - time.monotonic()), "taking off")
        if self.phase is not Phase.TAKEOFF:
            return False
        failure = takeoff_failed()
        if failure is not None:
            log.error("take-off failed: %s", failure)
            self.status_reason = f"take-off failed: {failure}"
            self._move(Ev.TAKEOFF_FAILED, failure)
            return False
        if not reached:
            self._move(Ev.TAKEOFF_FAILED, f"did not reach {alt:g} m in {TAKEOFF_TIMEOUT_S:g} s")
            return False
        return True

    async def _climb_in_offboard(self, done, deadline: float) -> bool:
        """Stream velocity setpoints straight up (PX4 takes OFFBOARD only with a stream), select
        OFFBOARD and keep streaming until ``done()`` or ``deadline``; the climb ends in a zero-velocity
        setpoint, which the caller's OFFBOARD hand-over goes on streaming."""
        st = self.backend.status
        if not await self._stream_then_offboard(TAKEOFF_CLIMB_M_S):
            log.error("OFFBOARD refused: the take-off cannot be flown")
            return False
        reached = False
        while self.phase is Phase.TAKEOFF and time.monotonic() < deadline:
            self.backend.send_hold(st.last_sample.time_boot_ms, climb_m_s=TAKEOFF_CLIMB_M_S)
            if await self._wait_for(done, SETPOINT_PERIOD_S, "climbing in OFFBOARD"):
                reached = True
                break
        self.backend.send_hold(st.last_sample.time_boot_ms)
        return reached

    async def _stream_then_offboard(self, climb_m_s: float) -> bool:
        """PX4 takes OFFBOARD only with a setpoint stream: a second of ``send_hold`` at
        ``climb_m_s``, then the mode asked for; True when the autopilot accepted it."""
        for _ in range(20):
            self.backend.send_hold(self.backend.status.last_sample.time_boot_ms, climb_m_s=climb_m_s)
            await asyncio.sleep(SETPOINT_PERIOD_S)
        return await self.backend.set_mode("OFFBOARD")

    def _airborne(self) -> bool:
        """Armed and in the air above a third of the mission's altitude (a restart after the
        companion was killed: the autopilot's own failsafe holds it there)."""
        st = self.backend.status
        if not st.armed or st.last_sample is None:
            return False
        altitude = float(self._state(st.last_sample).pos_enu_m[2])
        in_air = st.in_air if st.in_air is not None else altitude > 0.5
        return bool(in_air and altitude > 0.3 * self.mission.altitude_m)

    async def _takeoff(self) -> bool:
        fw = self.pre.firmware
        st = self.backend.status
        if fw == "ardupilot":
            log.info("selecting GUIDED")
            if not await self.backend.set_mode("GUIDED") or not await self._wait_for(
                    lambda: st.mode == "GUIDED", 5.0, "selecting GUIDED"):
                if self.phase is Phase.TAKEOFF:
                    self._move(Ev.TAKEOFF_FAILED, "GUIDED refused")
                return False
        self._takeoff_mode_set = True
        if self._airborne():
            log.info("the vehicle is already flying (%.1f m, %s): no take-off, taking control at its altitude",
                     self._state(st.last_sample).pos_enu_m[2], st.mode)
        elif not await self._arm_and_climb():
            return False
        if fw == "px4":
            log.info("streaming setpoints, then selecting OFFBOARD")
            if not await self._stream_then_offboard(0.0) or not await self._wait_for(
                    lambda: st.mode == "OFFBOARD", 2.0, "selecting OFFBOARD"):
                if self.phase is Phase.TAKEOFF:
                    self._move(Ev.TAKEOFF_FAILED, "OFFBOARD refused")
                return False
        self._move(Ev.TAKEOFF_DONE, f"at {self._state(st.last_sample).pos_enu_m[2]:.1f} m")
        self._engage()
        return True
