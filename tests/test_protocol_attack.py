"""An active keyless attacker against the authenticated receiver (docs/protocol.md, "Threat model"):
the delay attack (bus/attack.py) and every single injected frame around a step, on the Python
reference and the generated C in lockstep (every decision and state field compared after every
call).  A test passes only if every true step is applied at its own AUTH_CMD with its own values
and no injected or replayed frame ever applies anything."""

from __future__ import annotations

import random

import pytest
from test_protocol_auth import Node
from test_protocol_receiver import ROBOT, raw_frame, servo, thrust

from bus.attack import DelayAttack
from busr.protocol import codec, spec
from busr.protocol.receiver import ACCEPTED, MAC_PER_PERIOD

H = spec.CONTROL_PERIOD_US


def values(k: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Thrust and servo of step k: distinct for every k < 3800, so the output names the step."""
    return (0.001 * (k % 3800), 1.0, 2.0, 0.5), (0.1, -0.2, 0.0002 * (k % 2600), -0.5)


def quantised(k: int) -> tuple[list[float], list[float]]:
    """The output a receiver drives after applying step k."""
    f, chi = values(k)
    t = codec.decode(spec.THRUST, thrust(0, f)[1])
    s = codec.decode(spec.SERVO, servo(0, chi)[1])
    return [t[f"thrust_{i}"] for i in range(1, 5)], [s[f"servo_{i}"] for i in range(1, 5)]


@pytest.mark.parametrize("delay", [5, 25, 250])
def test_the_delay_attack_applies_no_replay_and_every_true_step_on_time(delay):
    n = Node()
    attack = DelayAttack([ROBOT], delay)
    steps = delay + 100
    spent = []
    for k in range(steps):
        frames = n.step(*values(k))
        n.t_us += H
        for i, (can_id, data) in enumerate(frames):
            before = n.state.applied
            r = n.frame(n.now, can_id, data)
            if i == 2:  # the true AUTH_CMD: this step, now
                assert r == ACCEPTED and n.state.applied == before + 1, f"step {k} not applied on time"
                assert n.output() == quantised(k)
                spent.append(MAC_PER_PERIOD - n.state.mac_budget)
            for inj in attack.observe(can_id, data):
                before = n.state.applied
                n.frame(n.now, *inj)
                assert n.state.applied == before, f"step {k}: an injected or replayed frame applied a pair"
                assert n.output() == quantised(k) or i < 2
    assert n.state.applied == steps  # every true step, no replay
    assert attack.injected == steps and attack.replayed == steps - delay
    assert spent[0] == 1 and set(spent[1:]) == {2}  # the forged thrust candidate costs one CMAC


def test_without_an_attacker_every_step_costs_exactly_one_cmac():
    n = Node()
    for k in range(40):
        assert n.send(n.step(*values(k))) == [ACCEPTED] * 3
        assert MAC_PER_PERIOD - n.state.mac_budget == 1
    assert n.state.applied == 40


# ------------------------------------------------------------------------ every single injected frame

RNG = random.Random(19)


def _injections(true_step: list[tuple[int, bytes]]) -> list[tuple[str, int, bytes]]:
    """Every kind of keyless frame with a valid CRC, for every alive counter."""
    out = []
    fresh_hi_true = (true_step[2][1][1] >> 4) & 0xF
    for c in range(16):
        for name, raw in (("zero", 0), ("max", None)):
            t = {s.name: (s.raw_max if raw is None else 0) for s in spec.THRUST.values}
            v = {s.name: (s.raw_max if raw is None else 0) for s in spec.SERVO.values}
            out.append((f"thrust/{name}", c, raw_frame(spec.THRUST, ROBOT, c, t)))
            out.append((f"servo/{name}", c, raw_frame(spec.SERVO, ROBOT, c, v)))
        for hi in sorted({0, 7, 15, fresh_hi_true}):
            mac = RNG.getrandbits(48)
            out.append(
                (f"auth/hi{hi}", c, codec.encode(spec.AUTH, {"fresh_hi": hi, "mac": mac}, ROBOT, c).data)
            )
        out.append(("sync", c, codec.encode(spec.SYNC, {"mac": RNG.getrandbits(48)}, ROBOT, c).data))
        for mac in (0, RNG.getrandbits(48)):
            reset = codec.encode(spec.ESTOP, {"action": spec.ESTOP_RESET, "mac": mac}, ROBOT, c).data
            out.append((f"reset/mac{int(mac != 0)}", c, reset))
    return out


ID = {"thrust": spec.THRUST, "servo": spec.SERVO, "auth": spec.AUTH, "sync": spec.SYNC, "reset": spec.ESTOP}
POSITIONS = ("before THRUST", "between THRUST and SERVO", "between SERVO and AUTH", "after AUTH")


@pytest.mark.parametrize("position", range(4), ids=POSITIONS)
def test_no_single_injected_frame_cancels_or_delays_a_true_step(position):
    """Any one frame of our ids (any counter, content, a valid CRC, no key) at any position around
    a step: that step and the next ones are applied at their own AUTH_CMD with their values.
    (A STOP is not in the list: any sender may stop a robot, by design.)"""
    template = Node().step(*values(3))
    cases = _injections(template)
    for kind, counter, data in cases:
        n = Node()
        for k in range(8):
            frames = n.step(*values(k))
            can_id = ID[kind.split("/")[0]].can_id(ROBOT)
            if k == 3:
                frames.insert(position, (can_id, data))
            n.t_us += H
            for can_id_, data_ in frames:
                before = n.state.applied
                r = n.frame(n.now, can_id_, data_)
                if (can_id_, data_) == (can_id, data) and k == 3:
                    assert n.state.applied == before, f"{kind} c={counter} applied a pair"
                elif can_id_ == spec.AUTH.can_id(ROBOT):
                    assert r == ACCEPTED, f"{kind} c={counter} at {POSITIONS[position]}: step {k} refused"
                    assert n.output() == quantised(k)
        assert n.state.applied == 8, f"{kind} c={counter} at {POSITIONS[position]}"
