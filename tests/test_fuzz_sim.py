"""Fuzzing the simulator's sans-I/O MAVLink endpoint (:class:`sim.mavlink.MavlinkVehicle`): random
bytes, damaged frames of valid messages, and valid messages of every type it handles with random
field values (NaN and infinite floats, out-of-range enums, unknown commands and parameters), fed
to :meth:`~sim.mavlink.MavlinkVehicle.receive` between random stretches of
:meth:`~sim.mavlink.MavlinkVehicle.advance`.

What a user of the simulator relies on, whatever arrives on a link: nothing raises out of the
endpoint and no handler trips over a value (``handler_errors`` stays 0: bad values are refused,
not crashed on); the plant's state stays finite; damaged frames are counted and never handled;
and the vehicle arms (and so leaves the ground) only after an arm command that was really sent.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, strategies as st

from fuzz_support import FLOAT32, bit_flipped, messages, pack, truncated
from sim.autopilot.fence import FENCE_COMMANDS
from sim.mavlink import MavlinkVehicle, SimConfig
from sim_support import M, MemClient

HANDLED = tuple(sorted(MavlinkVehicle._HANDLERS))
COMMAND_IDS = tuple(sorted(MavlinkVehicle._COMMANDS))
PARAM_NAMES = tuple(MavlinkVehicle(SimConfig()).params.names)
ARM = M.MAV_CMD_COMPONENT_ARM_DISARM

_target_system = st.sampled_from((1, 1, 1, 0, 2, 255))
_target_component = st.sampled_from((1, 1, 0, 190))
_command = st.one_of(st.sampled_from(COMMAND_IDS), st.integers(0, 65535))
_param = st.one_of(st.sampled_from((0.0, 1.0, 2.0, 4.0, 21196.0, 10.0, -1.0)), FLOAT32)
_unit_quat = st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda q: sum(x * x for x in q) > 0.01).map(
    lambda q: [x / math.sqrt(sum(y * y for y in q)) for x in q])
_quat = st.one_of(_unit_quat, st.lists(FLOAT32, min_size=4, max_size=4))
_param_id = st.one_of(st.sampled_from(PARAM_NAMES).map(str.encode), st.binary(max_size=16))

#: the fields whose random values would almost never hit what the handlers look at: drawn from
#: the values that matter (the vehicle's system and component, its commands, parameters,
#: mission types, masks and modes) as often as from the whole range
_FIXED = {
    "target_system": _target_system,
    "target_component": _target_component,
    "command": _command,
    "param1": _param,
    "param2": _param,
    "param_id": _param_id,
    "param_index": st.one_of(st.integers(-2, len(PARAM_NAMES) + 1), st.integers(-(2**15), 2**15 - 1)),
    "q": _quat,
    "mission_type": st.sampled_from((0, 1, 2, 3, 255)),
    "count": st.one_of(st.integers(0, 5), st.integers(0, 2**16 - 1)),
    "seq": st.one_of(st.integers(0, 5), st.integers(0, 2**16 - 1)),
    "custom_mode": st.one_of(st.integers(0, 30), st.integers(0, 2**32 - 1)),
    "base_mode": st.sampled_from((1, 0, 81, 209, 255)),
    "coordinate_frame": st.one_of(st.integers(0, 21), st.integers(0, 255)),
    "frame": st.one_of(st.integers(0, 21), st.integers(0, 255)),
}


def _message_class(name: str):
    return getattr(M, f"MAVLink_{name.lower()}_message")


def _fixed_for(cls, name: str) -> dict:
    fixed = {k: v for k, v in _FIXED.items() if k in cls.fieldnames}
    if name == "SET_ATTITUDE_TARGET":
        fixed["type_mask"] = st.one_of(st.sampled_from((0, 7, 128, 64, 71)), st.integers(0, 255))
    elif "type_mask" in cls.fieldnames:  # SET_POSITION_TARGET_*: position, velocity, both, acceleration
        fixed["type_mask"] = st.one_of(st.sampled_from((0b110111111000, 0b110111000111, 0b110111000000,
                                                        0b110000111111, 0)), st.integers(0, 2**16 - 1))
    if name in ("MISSION_ITEM", "MISSION_ITEM_INT"):
        fixed["command"] = st.one_of(st.sampled_from(sorted(FENCE_COMMANDS)), _command)
    return fixed


#: any message the simulator handles, every field random (see _FIXED)
handled_messages = st.one_of([messages(_message_class(n), **_fixed_for(_message_class(n), n)) for n in HANDLED])


def fresh(gps_fix_delay_s: float = 0.0) -> tuple[MavlinkVehicle, MemClient]:
    sim = MavlinkVehicle(SimConfig(gps_fix_delay_s=gps_fix_delay_s))
    return sim, MemClient(sim, "fuzz")


def assert_plant_finite(sim: MavlinkVehicle) -> None:
    ps = sim.vehicle.plant  # PlantState refuses a non-finite attitude itself
    for name in ("pos_ned_m", "vel_ned_m_s", "quat_ned_frd", "rate_frd_rad_s", "rotor_rad_s"):
        value = getattr(ps, name)
        assert np.all(np.isfinite(value)), f"plant {name} = {value}"


def is_arm_command(msg) -> bool:
    """A COMMAND_LONG / COMMAND_INT asking this vehicle to arm (what alone may arm it)."""
    return (msg.get_type() in ("COMMAND_LONG", "COMMAND_INT") and msg.command == ARM and msg.param1 == 1.0
            and msg.target_system in (0, 1) and msg.target_component in (0, 1))


# --- random bytes -------------------------------------------------------------------------------------------


@given(chunks=st.lists(st.binary(min_size=1, max_size=400), min_size=1, max_size=8), datagram=st.booleans(),
       frames=st.integers(0, 20))
def test_random_bytes_are_counted_and_never_move_the_vehicle(chunks, datagram, frames):
    sim = MavlinkVehicle(SimConfig(gps_fix_delay_s=0.0))
    link = sim.add_link("fuzz", datagram=datagram)
    for chunk in chunks:
        sim.receive(link, chunk)
        sim.advance(4 * frames)
    c = sim.links[link].counters
    assert c.bytes == sum(map(len, chunks))
    assert c.handler_errors == 0
    if datagram and c.packets == 0:
        assert c.junk_bytes + c.bad_crc + c.truncated + c.unknown_messages > 0  # every datagram left a trace
    assert not sim.vehicle.armed
    assert_plant_finite(sim)
    assert sim.vehicle.plant.on_ground


# --- damaged frames of valid messages ---------------------------------------------------------------------------


@st.composite
def damaged_frames(draw):
    msg = draw(handled_messages)
    frame = pack(M.MAVLink(None, srcSystem=255, srcComponent=190), msg)
    how = draw(st.sampled_from(("truncated", "bit flipped")))
    return how, (draw(truncated(frame)) if how == "truncated" else draw(bit_flipped(frame)))


@given(damaged=damaged_frames())
def test_a_damaged_frame_is_counted_and_not_handled(damaged):
    how, data = damaged
    sim, client = fresh()
    sim.advance(40)
    before = sim.links[client.link].counters.snapshot()
    client.send_raw(data)
    after = sim.links[client.link].counters.snapshot()
    assert after["packets"] == before["packets"], f"a {how} frame was handled"
    grew = {k: after[k] - before[k] for k in ("junk_bytes", "bad_crc", "truncated", "unknown_messages")}
    assert sum(grew.values()) > 0, f"a {how} frame left no count"
    if how == "truncated":
        assert grew["truncated"] == 1
    assert not sim.vehicle.armed


# --- valid messages with random values, on the ground ---------------------------------------------------------


@given(script=st.lists(st.tuples(handled_messages, st.integers(0, 25)), min_size=1, max_size=12))
def test_random_messages_never_crash_a_handler_nor_arm_unasked(script):
    sim, client = fresh()
    asked_to_arm = False
    for msg, frames in script:
        asked_to_arm |= is_arm_command(msg)
        client.send(msg)
        sim.advance(4 * frames)
        assert sim.links[client.link].counters.handler_errors == 0
        assert_plant_finite(sim)
        if sim.vehicle.armed or not sim.vehicle.plant.on_ground:
            assert asked_to_arm, f"armed or off the ground without an arm command: {[m for m, _ in script]}"


def test_a_reposition_with_nan_flags_is_refused_not_an_error():
    """Found by the test above: MAV_CMD_DO_REPOSITION with NaN in param2 (its flags) raised in the
    handler (int(nan)).  Outside GUIDED, NaN flags are no flags (ArduCopter casts the float to an
    integer): the command is refused, the mode unchanged, and nothing counts as an error."""
    sim, client = fresh()
    mode = sim.vehicle.mode
    ack = client.command(M.MAV_CMD_DO_REPOSITION, 0.0, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan)
    assert ack.result == M.MAV_RESULT_FAILED
    assert sim.vehicle.mode == mode and sim.links[client.link].counters.handler_errors == 0


# --- setpoints, parameters and commands in flight ---------------------------------------------------------------

_SETPOINT_TYPES = ("SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT",
                   "RC_CHANNELS_OVERRIDE", "PARAM_SET", "COMMAND_LONG", "COMMAND_INT")
in_flight_messages = st.one_of([
    messages(_message_class(n), **{**_fixed_for(_message_class(n), n), "target_system": st.just(1),
                                    "target_component": st.just(1)})
    for n in _SETPOINT_TYPES
])


def attitude_fields_used(msg) -> list[float]:
    """The fields of a SET_ATTITUDE_TARGET its type_mask does not tell the vehicle to ignore."""
    used = [msg.thrust]
    if not msg.type_mask & 128:
        used += msg.q
    if not msg.type_mask & 7:
        used += [msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate]
    return used


def airborne() -> tuple[MavlinkVehicle, MemClient]:
    """Armed in GUIDED, climbing on an attitude setpoint (thrust 0.8: a climb rate)."""
    sim, c = fresh()
    sim.advance(8)
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 4).result == M.MAV_RESULT_ACCEPTED
    assert c.command(ARM, 1).result == M.MAV_RESULT_ACCEPTED
    for _ in range(25):
        c.send(c.mav.set_attitude_target_encode(0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.8))
        sim.step_frame()
    assert not sim.vehicle.plant.on_ground
    return sim, c


@given(script=st.lists(st.tuples(in_flight_messages, st.integers(0, 25)), min_size=1, max_size=12))
def test_setpoints_with_any_values_keep_the_plant_finite_in_flight(script):
    sim, client = airborne()
    for msg, frames in script:
        rejected = sim.links[client.link].counters.rejected_setpoints
        client.send(msg)
        if msg.get_type() == "SET_ATTITUDE_TARGET" and not all(math.isfinite(v) for v in attitude_fields_used(msg)):
            assert sim.links[client.link].counters.rejected_setpoints == rejected + 1
        sim.advance(4 * frames)
        assert sim.links[client.link].counters.handler_errors == 0
        assert_plant_finite(sim)
