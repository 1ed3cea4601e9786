"""Rolling counters on a lossy bus and under attack (gradientd.can.sequence, issue #28).

Properties through the decoder (gradientd's own DBC, ENGINE_DATA every 10 ms and
BRAKE_DATA every 20 ms, both with a counter and a checksum):

- random loss and random single-bit errors, in bursts anywhere, never give a second-sender
  verdict nor refuse a good frame: every frame that arrived intact is used but the first
  CONFIRM_FRAMES of each sequence, and every value used is the one its frame carried;
- a forged sequence interleaved with the real one (its own counter, or one following the
  real counter, or replayed counters; at half to three times the real rate, any phase)
  always gives the verdict, and no forged value is ever used while the real sender's
  frames arrive; where real frames are lost too, a forged frame can be used only in the
  slot of a lost real frame with its counter (what no counter check can tell);
- after the spoofer stops, the real sender's frames are used again a window later.
"""

from __future__ import annotations

import functools
import itertools
import math
import random
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gradientd.can.can_section import parse_can
from gradientd.can.codec import FrameDecoder, MessagePacker
from gradientd.can.sequence import (
    ACCEPT,
    CONFIRM_FRAMES,
    EVIDENCE,
    LOCKED,
    START,
    STRAY,
    CounterTrack,
)
from gradientd.samples import Signal
from gradientd.validate import load_yaml

ENGINE, BRAKE = 0xA0, 0xD0
FORGED_NM = 900.0  # the forged torque (the real one is 40-60 N*m, never this)


CONFIG = Path(__file__).resolve().parents[2] / "configs" / "jaguar-xkr.yaml"


@functools.cache
def jaguar_can():
    """The example config's CAN side (a plain function: hypothesis draws no fixtures)."""
    root = load_yaml(CONFIG)
    return parse_can(root.section("can"), root.section("signals"), CONFIG.parent)


def packers(can):
    db = can.db
    return MessagePacker(db.get_message_by_name("ENGINE_DATA")), MessagePacker(
        db.get_message_by_name("BRAKE_DATA")
    )


def real_torque(k: int) -> float:
    return 40.0 + (k % 21)  # a different value per frame (whole N*m: exact in the DBC)


def real_bus(can, n: int, jitter_s: float, rng: random.Random):
    """(t, id, payload, counter, value, k) of the real ECUs: ENGINE_DATA every 10 ms,
    BRAKE_DATA every 20 ms, with send jitter."""
    eng, brk = packers(can)
    frames = []
    for k in range(n):
        t = k * 0.01 + rng.uniform(0.0, jitter_s)
        value = real_torque(k)
        frames.append((t, ENGINE, eng.pack({"EngineTorque": value}, k % 16), k % 16, value, k))
        if k % 2 == 0:
            tb = k * 0.01 + 0.003 + rng.uniform(0.0, jitter_s)
            frames.append((tb, BRAKE, brk.pack({"BrakePressure": 2.0}, (k // 2) % 16), 0, 2.0, k))
    frames.sort(key=lambda f: f[0])
    return frames


faults = st.lists(
    st.tuples(st.integers(0, 399), st.integers(1, 14), st.sampled_from(["lost", "flip"])),
    max_size=25,
)


@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(faults=faults, jitter_ms=st.floats(0.0, 3.0), seed=st.integers(0, 2**16))
def test_random_loss_and_bit_errors_are_never_a_second_sender(faults, jitter_ms, seed):
    can, smap = jaguar_can()
    rng = random.Random(seed)
    frames = real_bus(can, 400, jitter_ms / 1000.0, rng)
    hit: dict[int, str] = {}  # index into frames -> fault
    for start, length, kind in faults:
        for i in range(start, min(start + length, len(frames))):
            hit.setdefault(i, kind)
    events = []
    decoder = FrameDecoder(can.db, smap, can_settings=can, on_event=lambda *e: events.append(e))
    used = []
    intact = flipped = 0
    arrived: dict[int, list[float]] = {ENGINE: [], BRAKE: []}
    for i, (t, fid, data, _, _, _) in enumerate(frames):
        if hit.get(i) == "lost":
            continue
        if hit.get(i) == "flip":
            bit = rng.randrange(len(data) * 8)
            data = bytes(b ^ (1 << bit % 8) if j == bit // 8 else b for j, b in enumerate(data))
            flipped += 1
        else:
            intact += 1
            arrived[fid].append(t)
        used += decoder.decode(fid, data, t)
    used += decoder.advance(10.0)
    reasons = {reason for _, reason in decoder.rejects}
    assert reasons <= {"bad_checksum"}, decoder.rejects
    assert sum(decoder.rejects.values()) == flipped
    assert not events and not decoder.second_sender
    assert not any(math.isnan(s.value) for s in used)  # nothing withdrawn
    # every intact frame used, but the first frames of each sequence (a gap > 100 ms
    # starts one), with the very value it carried
    n_used = sum(decoder.used.values())
    assert n_used + sum(decoder.unconfirmed.values()) == intact
    # a sequence starts at the first frame and after a gap past the staleness (0.1 s)
    starts = sum(1 + sum(b - a > 0.1 for a, b in itertools.pairwise(ts)) for ts in arrived.values())
    assert sum(decoder.unconfirmed.values()) <= CONFIRM_FRAMES * starts
    sent = {round(t, 9): value for t, fid, _, _, value, _ in frames if fid == ENGINE}
    for s in used:
        if s.signal is Signal.ENGINE_TORQUE:
            assert s.value == sent[round(s.t_s, 9)]


@settings(max_examples=250, deadline=None)
@given(
    mode=st.sampled_from(["own", "follow", "replay"]),
    rate=st.sampled_from([0.5, 1, 2, 3]),
    phase=st.floats(0.05, 0.95),
    spoof0=st.integers(0, 15),
    start=st.integers(20, 150),
    length=st.integers(12, 150),
    jitter_ms=st.floats(0.0, 2.0),
    losses=st.lists(st.integers(0, 399), max_size=12),
    seed=st.integers(0, 2**16),
)
@pytest.mark.slow
def test_a_forged_interleaved_sequence_is_found_and_never_used(
    mode, rate, phase, spoof0, start, length, jitter_ms, losses, seed
):
    can, smap = jaguar_can()
    rng = random.Random(seed)
    eng, _ = packers(can)
    real = real_bus(can, 600, jitter_ms / 1000.0, rng)
    lost_real = {k for k in losses if start - 2 <= k < start + length + 2}
    real = [f for f in real if not (f[1] == ENGINE and f[5] in lost_real)]
    forged = []
    every = max(1, round(1 / rate))  # a half-rate spoofer sends after every other frame
    per = max(1, int(rate))
    c = spoof0
    for k in range(start, start + length):
        if k % every:
            continue
        for j in range(per):
            t = k * 0.01 + 0.01 * (phase + j) / (per + 0.5)
            if mode == "own":
                c = (c + 1) % 16
            elif mode == "follow":  # the real counter + 1, + 2 ...: it reads the bus
                c = (k + 1 + j) % 16
            else:  # replayed: the counter the real sender just sent
                c = k % 16
            data = eng.pack({"EngineTorque": FORGED_NM}, c)
            forged.append((t, ENGINE, data, c, FORGED_NM, k))
    frames = sorted(real + forged, key=lambda f: f[0])
    events = []
    decoder = FrameDecoder(can.db, smap, can_settings=can, on_event=lambda *e: events.append(e))
    used = []
    for t, fid, data, _, _, _ in frames:
        used += decoder.decode(fid, data, t)
    used += decoder.advance(10.0)
    assert ("ENGINE_DATA", "second_sender", True) in events, dict(decoder.rejects)
    assert ("ENGINE_DATA", "second_sender", False) in events  # it went, a window later
    # while it was there the torque was withdrawn (INPUT_INVALID), not held until stale
    torque = [s for s in used if s.signal is Signal.ENGINE_TORQUE]
    assert any(math.isnan(s.value) for s in torque)
    assert not any(math.isnan(s.value) for s in torque if s.t_s < (start - 3) * 0.01)
    forged_used = [s for s in used if s.value == FORGED_NM]
    by_t = {round(f[0], 9): f for f in forged}
    for s in forged_used:  # only where the real frame of its counter was lost
        _, _, _, counter, _, k = by_t[round(s.t_s, 9)]
        assert any(lk % 16 == counter and abs(lk - k) <= 2 for lk in lost_real), (s, lost_real)
    # the real sender's frames are used again after the spoofer stopped
    end = (start + length) * 0.01 + 1.5
    assert any(s.t_s > end and s.signal is Signal.ENGINE_TORQUE for s in used)


@pytest.mark.slow
def test_no_forged_value_is_used_when_no_real_frame_is_lost() -> None:
    """The property above with no loss, every mode and rate at ten phases: not one."""
    can, smap = jaguar_can()
    eng, _ = packers(can)
    for mode in ("own", "follow", "replay"):
        for per in (1, 2, 3):
            for p in range(10):
                decoder = FrameDecoder(can.db, smap, can_settings=can)
                frames = [(f[0], f[1], f[2]) for f in real_bus(can, 300, 0.0, random.Random(p))]
                for k in range(100, 200):
                    for j in range(per):
                        c = {"own": 3 * k + j + p, "follow": k + 1 + j, "replay": k}[mode] % 16
                        t = k * 0.01 + 0.01 * (0.05 + 0.09 * p + j) / (per + 0.5)
                        frames.append((t, ENGINE, eng.pack({"EngineTorque": FORGED_NM}, c)))
                frames.sort(key=lambda f: f[0])
                used = [s for t, fid, data in frames for s in decoder.decode(fid, data, t)]
                assert FORGED_NM not in {s.value for s in used}, (mode, per, p)
                assert decoder.rejects[("ENGINE_DATA", "second_sender")] > 50


# -- the tracker on its own -----------------------------------------------------------------


def feed(track: CounterTrack, frames):
    return [track.observe(c % 16, t) for c, t in frames]


def test_a_counter_restart_is_a_new_sequence_not_a_second_sender() -> None:
    """An ECU that restarts its counter (a reset without a gap): one stray, then its new
    sequence is the sequence, held back at its start like any other."""
    track = CounterTrack(16, 1, 0.01, 0.1)
    out = feed(track, [(k, k * 0.01) for k in range(10)])
    assert out == [START] * 3 + [ACCEPT] * 7
    out = feed(track, [(k, 0.1 + k * 0.01) for k in range(5)])  # 9 -> 0: restarted
    assert out == [STRAY, START, START, ACCEPT, ACCEPT]
    assert track.evidence_t == -math.inf and not track.locked(0.2)


def test_one_corrupted_frame_whose_checksum_still_matched_is_one_stray() -> None:
    track = CounterTrack(16, 1, 0.01, 0.1)
    frames = [(k, k * 0.01) for k in range(40)]
    frames[20] = (11, 0.20)  # counter garbled, checksum matched by chance
    out = feed(track, frames)
    assert out.count(STRAY) == 1 and EVIDENCE not in out and LOCKED not in out
    assert out[21:] == [ACCEPT] * 19


def test_two_senders_taking_turns_are_evidence_twice_then_locked() -> None:
    track = CounterTrack(16, 1, 0.01, 0.1)
    frames = []
    for k in range(30):
        frames.append((k, k * 0.01))
        if k >= 10:
            frames.append((7 + k, k * 0.01 + 0.005))
    out = feed(track, frames)
    first = out.index(EVIDENCE)
    assert LOCKED in out[first:] and out[-1] == LOCKED
    assert track.locked(0.3) and not track.locked(1.4)


def test_the_period_is_learned_where_the_dbc_gives_none() -> None:
    track = CounterTrack(16, 1, 0.0, 0.5)  # a 0.5 s staleness
    assert track.period_s == 0.0
    rng = random.Random(1)
    feed(track, [(k, k * 0.02 + rng.uniform(0, 0.002)) for k in range(40)])
    assert 0.018 < track.period_s < 0.022
    # past half the counter's range only with the time for it: 12 steps in 0.24 s is 11 lost
    assert track.observe((39 + 12) % 16, 39 * 0.02 + 0.24) == ACCEPT and track.lost == 11


def test_a_long_jump_without_the_time_for_it_is_a_stray() -> None:
    """Six steps back (10 ahead on a 4-bit counter) 2 ms after the last frame are not nine
    lost frames, nor 3 steps ahead 1 ms after it two; one step back, the counter of the
    frame 12 ms before, is a far fork: a stray on its own (a bit error in the counter
    does that); the counter of the last frame again 2 ms after it is evidence."""
    cases = ((10, 0.002, STRAY), (3, 0.001, STRAY), (15, 0.002, STRAY), (0, 0.002, EVIDENCE))
    for jump, dt, outcome in cases:
        track = CounterTrack(16, 1, 0.01, 0.1)
        feed(track, [(k, k * 0.01) for k in range(10)])
        assert track.observe((9 + jump) % 16, 0.09 + dt) == outcome
        assert track.lost == 0


def test_far_forks_in_a_run_are_evidence() -> None:
    """A spoofer just after each real frame, with the counter the real one will carry:
    every real frame then repeats a counter 0.9 cycles old (far forks, each a stray on
    its own); two within FAR_FORK_RUN cycles are evidence, and a second sender is found."""
    track = CounterTrack(16, 1, 0.01, 0.1)
    frames = [(k, k * 0.01) for k in range(10)]
    for k in range(10, 20):
        frames += [(k, k * 0.01), (k + 1, k * 0.01 + 0.001)]
    out = feed(track, sorted(frames, key=lambda f: f[1]))
    assert EVIDENCE in out and out[-1] == LOCKED
