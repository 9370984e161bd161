"""Hypothesis strategies for wire messages, built from each type's field kinds."""

from __future__ import annotations

from hypothesis import strategies as st

from firmware_protocol import codec as c

_NAME_CHARS = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_"
names = st.builds(lambda a, b: a + b, st.sampled_from(_NAME_CHARS[:52]),
                  st.text(_NAME_CHARS, max_size=15))
uints = st.integers(0, c.INT_MAX)
KIND = {
    "int": st.integers(c.INT_MIN, c.INT_MAX),
    "uint": uints,
    "token": st.integers(1, c.INT_MAX),
    "bool": st.booleans(),
    "name": names,
    "optname": st.none() | names,
    "optuint": st.none() | uints,
    "hex8": st.text("0123456789ABCDEF", min_size=8, max_size=8),
}


def message_of(cls):
    return st.builds(lambda *a: cls(*a), *(KIND[k] for k in cls.KINDS))


messages = st.one_of(*(message_of(cls) for cls in c.MESSAGE_TYPES.values()))


@st.composite
def frames(draw):
    msg = draw(messages)
    if msg.DIR == c.HOST:
        seq = draw(st.integers(1, c.SEQ_RING)) if msg.SEQUENCED else c.OOB_SEQ
    else:
        seq = draw(st.integers(0, c.SEQ_RING))
    return c.Frame(seq, msg)
