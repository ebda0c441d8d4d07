"""Hypothesis strategies shared by the fuzz tests (tests/test_fuzz_*.py): MAVLink messages of any
type with random field values, the damage a radio does to a frame (truncation, bit flips), and
the floats a broken sender writes (NaN, infinities, the float32 extremes).

The number of examples each test runs is the settings profile's (tests/conftest.py): a modest
one in the normal suite, a long budget from ``bench/fuzz.py``."""

from __future__ import annotations

from hypothesis import strategies as st

#: floats as a broken or hostile sender writes them: anything a float32 holds, NaN and the
#: infinities included, with the values that break arithmetic drawn often
NASTY = (float("nan"), float("inf"), float("-inf"), 3.4028234663852886e38, -3.4028234663852886e38, 1e-45, -0.0, 0.0,
         1.0, -1.0, 0.5, 1e6, -1e6)
FLOAT32 = st.one_of(st.sampled_from(NASTY), st.floats(width=32, allow_nan=True, allow_infinity=True))
FLOAT64 = st.one_of(st.sampled_from(NASTY + (1e308, -1e308)), st.floats(allow_nan=True, allow_infinity=True))

_INT_RANGES = {
    "uint8_t": (0, 2**8 - 1),
    "int8_t": (-(2**7), 2**7 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}


def _integers(kind: str) -> st.SearchStrategy[int]:
    lo, hi = _INT_RANGES[kind]
    edges = sorted({lo, hi, 0, 1, min(hi, 255), max(lo, -1)} - ({-1} if lo == 0 else set()))
    return st.one_of(st.sampled_from(edges), st.integers(lo, hi))


def _field(kind: str, length: int) -> st.SearchStrategy:
    if kind == "char":
        return st.binary(max_size=max(length, 1))
    if kind == "float":
        one = FLOAT32
    elif kind == "double":
        one = FLOAT64
    else:
        one = _integers(kind)
    return st.lists(one, min_size=length, max_size=length) if length else one


def message_fields(cls, **fixed: st.SearchStrategy) -> st.SearchStrategy[dict]:
    """Keyword arguments for a pymavlink message class: every field drawn from its wire type's
    whole range (floats with NaN and infinities), except those given as strategies in ``fixed``."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))  # array_lengths is in wire order
    parts = {name: fixed.get(name, _field(kind, lengths[name])) for name, kind in zip(cls.fieldnames, cls.fieldtypes)}
    return st.fixed_dictionaries(parts)


def messages(cls, **fixed: st.SearchStrategy) -> st.SearchStrategy:
    """Instances of a pymavlink message class with random field values (see :func:`message_fields`)."""
    return message_fields(cls, **fixed).map(lambda kw: cls(**kw))


def pack(mav, msg) -> bytes:
    """The frame of ``msg`` as ``mav`` (a pymavlink MAVLink object) sends it, counting its sequence."""
    data = bytes(msg.pack(mav))
    mav.seq = (mav.seq + 1) % 256
    return data


@st.composite
def truncated(draw, frame: bytes) -> bytes:
    """``frame`` cut short: at least its first byte, at most all but its last."""
    return frame[: draw(st.integers(1, len(frame) - 1))]


@st.composite
def bit_flipped(draw, frame: bytes) -> bytes:
    """``frame`` with exactly one bit flipped, anywhere (start byte, header, payload or CRC)."""
    bit = draw(st.integers(0, 8 * len(frame) - 1))
    out = bytearray(frame)
    out[bit // 8] ^= 1 << (bit % 8)
    return bytes(out)

