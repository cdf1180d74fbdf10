"""Checks of the FMU state: get and set, serialize and deserialize, corrupt state bytes."""
from __future__ import annotations

import os
import random
import zlib
from typing import NamedTuple

from ...fmi_status import ERROR
from ...fmi_status import status_name as sname
from ..exercise_rules import check, rule
from ..exercise_session import LEGAL, Defect, Session, Session3, need
from ..findings import ERROR as E, WARNING as W

_STATE = "robustness, beyond FMI 2.0 §2.1.8"
_STATE3 = "robustness, beyond FMI 3.0 §2.2.7.4"

STATE_RESTORES = rule(
    "exercise.state-restores", E, "FMI 2.0 §2.1.8",
    "fmi2SetFMUstate of a state from fmi2GetFMUstate, or from fmi2DeSerializeFMUstate of "
    "the bytes of fmi2SerializeFMUstate (in the same or a fresh instance), repeats the "
    "outputs that followed it, bit for bit")
STATE_MEMORY = rule(
    "exercise.state-memory", W, _STATE,
    "resident memory grows by at most 16 MiB over 200 fmi2GetFMUstate/fmi2FreeFMUstate "
    "cycles (a master saving a state every step would run out of memory)")
BYTES_LENGTH = rule(
    "exercise.state-bytes-length", W, _STATE,
    "fmi2DeSerializeFMUstate of bytes of another length than a serialized state "
    "(truncated, one byte, seven random bytes) returns fmi2Error")
BYTES_CONTENT = rule(
    "exercise.state-bytes-content", W, _STATE,
    "fmi2DeSerializeFMUstate of random bytes of a serialized state's length returns "
    "fmi2Error (FMI 2.0 gives no means to recognise them; a magic number or a checksum "
    "does)")
BYTES_DECODED = rule(
    "exercise.state-bytes-decoded", W, _STATE,
    "fmi2DeSerializeFMUstate of bytes in the FMU's own frame (its payload's length and "
    "its checksum rebuilt) around a payload it cannot use (b\"garbage!\", zeros, half "
    "the payload) returns fmi2Error at once, not a state that fmi2SetFMUstate or the next "
    "fmi2DoStep refuses")
SET_STATE_TRUTHFUL = rule(
    "exercise.set-state-truthful", E, "FMI 2.0 §2.1.3, §2.1.8",
    "fmi2SetFMUstate of a state that fmi2DeSerializeFMUstate accepted returns fmi2OK only "
    "when it restored it: not while it logs a message of status fmi2Error or worse")
STATE_RESTORES3 = rule(
    "exercise.fmi3-state-restores", E, "FMI 3.0 §2.2.7.4",
    "FMI 3.0: fmi3SetFMUState of a state from fmi3GetFMUState, or from "
    "fmi3DeserializeFMUState of fmi3SerializeFMUState's bytes (in the same or a fresh "
    "instance), repeats the outputs that followed it, bit for bit")
BYTES_LENGTH3 = rule(
    "exercise.fmi3-state-bytes-length", W, _STATE3,
    "FMI 3.0: fmi3DeserializeFMUState of bytes of another length than a serialized state "
    "(truncated, one byte, seven random bytes) returns fmi3Error")
BYTES_CONTENT3 = rule(
    "exercise.fmi3-state-bytes-content", W, _STATE3,
    "FMI 3.0: fmi3DeserializeFMUState of random bytes of a serialized state's length returns "
    "fmi3Error (a magic number or a checksum recognises them)")


@check("state", "with canGetAndSetFMUstate: run, fmi2GetFMUstate, run M steps, fmi2SetFMUstate, "
       "run M steps again; then 200 get/free cycles, measuring the resident memory", fmi=(2,),
       rules=(STATE_RESTORES, STATE_MEMORY))
def check_state(s: Session):
    need(s.cs.canGetAndSetFMUstate, "canGetAndSetFMUstate")

    def scenario():
        c = s.instance()
        c.init()
        c.run(s.steps)
        t = c.t
        state = c.get_state()
        first = c.run(s.steps)
        c.set_state(state)
        c.t = t
        again = c.run(s.steps)
        s.compare(first, again, STATE_RESTORES,
                  "after fmi2SetFMUstate the outputs differ")
        c.free_state(state)
        c.terminate()
        c.free()

    s.attempt("get, set and free the FMU state", scenario)
    s.attempt(f"{MEMORY_CYCLES} fmi2GetFMUstate/fmi2FreeFMUstate cycles", _memory, s)


#: Cycles of the memory probe, and the growth of the resident set that makes it a warning.
MEMORY_CYCLES = 200
MEMORY_LIMIT = 16 * 2**20


def _rss():
    """This process's resident set size in bytes (Linux), or None."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None


def _memory(s: Session):
    """A leak of FMU states shows as resident memory growing over get/free cycles (a warning:
    the standard says nothing of memory, but a master that saves states every step dies)."""
    c = s.instance()
    c.init()
    c.run(1)
    c.free_state(c.get_state())  # warm-up: first-time allocations are no leak
    before = _rss()
    if before is None:
        return
    head = len(s.lines)
    for _ in range(MEMORY_CYCLES):
        c.free_state(c.get_state())
    grown = _rss() - before
    s.lines[head:] = [f"... {MEMORY_CYCLES} times: fmi2GetFMUstate({c.name}, &state) -> fmi2OK; "
                      f"fmi2FreeFMUstate({c.name}, &state) -> fmi2OK"]
    c.terminate()
    c.free()
    if grown > MEMORY_LIMIT:
        raise Defect(STATE_MEMORY,
                     f"resident memory grew by {grown / 2**20:.1f} MiB: each FMU state leaks "
                     f"about {grown / MEMORY_CYCLES / 1024:.0f} KiB")


@check("serialize", "with canSerializeFMUstate: the same through fmi2SerializeFMUstate and "
       "fmi2DeSerializeFMUstate, into the same and into a fresh instance", fmi=(2,),
       rules=(STATE_RESTORES,))
def check_serialize(s: Session):
    need(s.cs.canSerializeFMUstate, "canSerializeFMUstate")

    def scenario():
        c = s.instance()
        c.init()
        c.run(s.steps)
        t = c.t
        state = c.get_state()
        data = c.serialize(state)
        c.free_state(state)
        first = c.run(s.steps)
        _st, restored = c.deserialize(data, expect=LEGAL)
        c.set_state(restored)
        c.t = t
        again = c.run(s.steps)
        s.compare(first, again, STATE_RESTORES,
                  "after fmi2DeSerializeFMUstate and fmi2SetFMUstate the outputs differ")
        c.free_state(restored)
        other = s.instance()  # the bytes carry the whole state: into a fresh instance
        other.init()
        _st, state2 = other.deserialize(data, expect=LEGAL)
        other.set_state(state2)
        other.t = t
        s.compare(first, other.run(s.steps), STATE_RESTORES,
                  "a fresh instance set to the deserialized state differs")
        other.free_state(state2)
        for inst in (c, other):
            inst.terminate()
            inst.free()

    s.attempt("serialize and deserialize the FMU state", scenario)




@check("corrupt-state", "with canSerializeFMUstate: fmi2DeSerializeFMUstate of a valid state's "
       "bytes truncated to half and by one byte, of b\"\\0\", of seeded random bytes of the "
       "valid length (at least 16) and of 7 seeded random bytes, then fmi2FreeInstance; and, "
       "where the valid bytes end in a checksum (FNV-1a, CRC-32, Adler-32) with the payload's "
       "length before the payload, that frame rebuilt around b\"garbage!\", zeros and half "
       "the payload, each accepted one set with fmi2SetFMUstate and stepped", fmi=(2,),
       rules=(BYTES_LENGTH, BYTES_CONTENT, BYTES_DECODED, SET_STATE_TRUTHFUL))
def check_corrupt_state(s: Session):
    need(s.cs.canSerializeFMUstate, "canSerializeFMUstate")
    good = []

    def capture():
        c = s.instance()
        c.init()
        c.run(2)
        state = c.get_state()
        good.append(c.serialize(state))
        c.free_state(state)
        c.terminate()
        c.free()

    s.attempt("a valid serialized state", capture)
    if not good:
        return
    data = good[0]
    rng = random.Random(s.cfg["seed"])
    payloads = [(data[: len(data) // 2], f"the first {len(data) // 2} of {len(data)} bytes"),
                (data[:-1], f"the first {len(data) - 1} of {len(data)} bytes"),
                (b"\0", 'b"\\0"'),
                (bytes(rng.randrange(256) for _ in range(max(len(data), 16))),
                 f"{max(len(data), 16)} random bytes (seed {s.cfg['seed']})"),
                (bytes(rng.randrange(256) for _ in range(7)),
                 f"7 random bytes (seed {s.cfg['seed']})")]
    for payload, label in payloads:
        if payload:
            # FMI 2.0 gives no means to recognise bytes of the right length as foreign
            rule = BYTES_CONTENT if len(payload) == len(data) else BYTES_LENGTH
            s.attempt(f"fmi2DeSerializeFMUstate with {label}", _corrupt, s, payload, label, rule)
    frame = infer_frame(data)
    if frame is None:
        return
    inner = data[frame.head + frame.width:len(data) - frame.checksum_size]
    for foreign, what in ((b"garbage!", 'b"garbage!"'), (bytes(len(inner)), f"{len(inner)} zero bytes"),
                          (inner[:len(inner) // 2], f"the first {len(inner) // 2} of its {len(inner)} bytes")):
        label = f"the FMU's frame ({frame.checksum} rebuilt) around {what}"
        s.attempt(f"fmi2DeSerializeFMUstate with {label}", _reframed, s, frame.rebuilt(data, foreign),
                  label)


class Frame(NamedTuple):
    """How a serialized state is framed, as read from a valid one: ``head`` bytes, then the
    payload's length (``width`` bytes, little-endian), the payload, and a checksum of all
    before it (``checksum_size`` bytes, little-endian, made by ``function``)."""

    head: int
    width: int
    checksum: str
    checksum_size: int
    function: object

    def rebuilt(self, data: bytes, payload: bytes) -> bytes:
        """``data``'s frame around ``payload``, its length and checksum made right."""
        body = data[:self.head] + len(payload).to_bytes(self.width, "little") + payload
        return body + self.function(body).to_bytes(self.checksum_size, "little")


def _fnv1a(bits: int):
    prime, offset = {32: (16777619, 2166136261), 64: (1099511628211, 14695981039346656037)}[bits]

    def fnv(data: bytes) -> int:
        h = offset
        for byte in data:
            h = ((h ^ byte) * prime) % 2**bits
        return h
    return fnv


#: The checksums a frame is recognised by: name, size in bytes, function.
CHECKSUMS = (("FNV-1a 64", 8, _fnv1a(64)), ("FNV-1a 32", 4, _fnv1a(32)),
             ("CRC-32", 4, zlib.crc32), ("Adler-32", 4, zlib.adler32))


def infer_frame(data: bytes) -> Frame | None:
    """The frame of a valid serialized state, if it ends in a checksum of :data:`CHECKSUMS`
    over the bytes before it and carries its payload's length (4 or 8 bytes, within the first
    64) just before the payload; else None (no frame to rebuild)."""
    for name, size, function in CHECKSUMS:
        if len(data) <= size or int.from_bytes(data[-size:], "little") != function(data[:-size]):
            continue
        for head in range(0, min(64, len(data) - size)):
            for width in (8, 4):
                end = head + width
                if end <= len(data) - size and \
                        int.from_bytes(data[head:end], "little") == len(data) - size - end:
                    return Frame(head, width, name, size, function)
    return None


def _reframed(s: Session, payload, label):
    """Foreign bytes in the FMU's own frame: refused by fmi2DeSerializeFMUstate, or a state
    that fmi2SetFMUstate truly restores (fmi2OK with no error logged, and the instance steps)."""
    c = s.instance()
    c.init()
    status, state = c.deserialize(payload, label, expect=None)
    if status == ERROR:
        c.free()
        return
    restored = c.set_state(state, expect=None)
    lied = restored in LEGAL and any(level >= ERROR for level in s.logged)
    stepped = c.step(expect=None) if restored in LEGAL and not lied else None
    c.free()
    if lied:
        s.finding(SET_STATE_TRUTHFUL,
                  f"fmi2DeSerializeFMUstate with {label}: fmi2SetFMUstate of it returned "
                  f"{sname(restored)} while it logged an error")
    if restored not in LEGAL or lied or stepped == ERROR:
        raise Defect(BYTES_DECODED,
                     f"fmi2DeSerializeFMUstate returned {sname(status)} for bytes that "
                     "fmi2SetFMUstate or fmi2DoStep then refuses; expected fmi2Error at once")


def _corrupt(s: Session, payload, label, rule):
    c = s.instance()
    c.init()
    status, _state = c.deserialize(payload, label, expect=None)
    c.free()
    if status != ERROR:
        raise Defect(rule, f"returned {sname(status, s.fmi)}, expected {sname(ERROR, s.fmi)}")




# --- FMI 3.0 ---------------------------------------------------------------------------------
@check("state", "with canGetAndSetFMUState: run, fmi3GetFMUState, run M steps, fmi3SetFMUState, "
       "run M steps again", fmi=(3,), rules=(STATE_RESTORES3,))
def check_state3(s: Session3):
    need(s.cs.canGetAndSetFMUstate, "canGetAndSetFMUState")

    def scenario():
        c = s.instance()
        c.init()
        c.run(2)
        state, t = c.get_state(), c.t
        first = c.run(s.steps)
        c.set_state(state)
        c.t = t
        again = c.run(s.steps)
        c.free_state(state)
        c.terminate()
        c.free()
        s.compare(first, again, STATE_RESTORES3, "after fmi3SetFMUState the outputs differ")
    s.attempt("fmi3GetFMUState, run, fmi3SetFMUState, run", scenario)


@check("serialize", "with canSerializeFMUState: the same through fmi3SerializeFMUState and "
       "fmi3DeserializeFMUState, into the same and into a fresh instance", fmi=(3,),
       rules=(STATE_RESTORES3,))
def check_serialize3(s: Session3):
    need(s.cs.canSerializeFMUstate, "canSerializeFMUState")

    def scenario(fresh):
        c = s.instance()
        c.init()
        c.run(2)
        state, t = c.get_state(), c.t
        data = c.serialize(state)
        first = c.run(s.steps)
        target = s.instance() if fresh else c
        if fresh:
            target.init()
        _st, restored = target.deserialize(data)
        target.set_state(restored)
        target.t = t
        again = target.run(s.steps)
        target.free_state(restored)
        c.free_state(state)
        for inst in ({c, target}):
            inst.terminate()
            inst.free()
        s.compare(first, again, STATE_RESTORES3, "after fmi3DeserializeFMUState"
                  + (" into a fresh instance" if fresh else "") + " the outputs differ")
    s.attempt("serialize, run, deserialize, run (same instance)", scenario, False)
    s.attempt("serialize, run, deserialize into a fresh instance, run", scenario, True)


@check("corrupt-state", "with canSerializeFMUState: fmi3DeserializeFMUState of a valid state's "
       "bytes truncated to half and by one byte, of b\"\\0\", of seeded random bytes of the "
       "valid length (at least 16) and of 7 seeded random bytes, then fmi3FreeInstance",
       fmi=(3,), rules=(BYTES_LENGTH3, BYTES_CONTENT3))
def check_corrupt_state3(s: Session3):
    need(s.cs.canSerializeFMUstate, "canSerializeFMUState")
    good = []

    def capture():
        c = s.instance()
        c.init()
        c.run(2)
        state = c.get_state()
        good.append(c.serialize(state))
        c.free_state(state)
        c.terminate()
        c.free()

    s.attempt("a valid serialized state", capture)
    if not good:
        return
    for payload, label in _corruptions(good[0], s.cfg["seed"]):
        rule_id = BYTES_CONTENT3 if len(payload) == len(good[0]) else BYTES_LENGTH3
        s.attempt(f"fmi3DeserializeFMUState with {label}", _corrupt, s, payload, label, rule_id)


def _corruptions(data: bytes, seed: int) -> list:
    """(bytes, what they are): a valid state's bytes made unusable, seeded."""
    rng = random.Random(seed)
    return [(p, label) for p, label in (
        (data[: len(data) // 2], f"the first {len(data) // 2} of {len(data)} bytes"),
        (data[:-1], f"the first {len(data) - 1} of {len(data)} bytes"),
        (b"\0", 'b"\\0"'),
        (bytes(rng.randrange(256) for _ in range(max(len(data), 16))),
         f"{max(len(data), 16)} random bytes (seed {seed})"),
        (bytes(rng.randrange(256) for _ in range(7)), f"7 random bytes (seed {seed})")) if p]
