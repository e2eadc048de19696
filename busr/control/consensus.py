"""Consensus outer loop (eq. 23): the desired velocity from the neighbours' messages."""

from __future__ import annotations

from collections.abc import Sequence

from busr.numeric.backends import Backend, Value
from busr.numeric.constants import constants
from busr.numeric.record import block
from busr.numeric.structs import CConstant

MESSAGE_POSITION = CConstant(0, "BUSR_MESSAGE_POSITION", "a neighbour broadcasts its position (the paper)")
MESSAGE_ERROR = CConstant(
    1, "BUSR_MESSAGE_ERROR", "a neighbour broadcasts its error against its VS reference"
)
MESSAGES = {"position": MESSAGE_POSITION, "error": MESSAGE_ERROR}


def fresh(b: Backend, max_age: Value, age: Value, valid: int) -> bool:
    """A neighbour's last message counts: one was received and it is at most ``max_age`` old."""
    return b.land(b.ieq(valid, 1), b.le(age, max_age))


@block
def desired_velocity(
    b: Backend,
    k1: Sequence[Value],
    alpha: Value,
    n: int,
    weights: Sequence[Value],
    pos: Sequence[Value],
    ref: Sequence[Value],
    ref_vel: Sequence[Value],
    neighbour_msg: Sequence[Sequence[Value]],
    neighbour_ref: Sequence[Sequence[Value]],
    message: int,
    max_age: Value,
    age_rate: Value,
    age: Sequence[Value],
    valid: Sequence[int],
) -> list[Value]:
    """Eq. 23, per RG axis a (all vectors in robot i's RG frame):

    v_d[a] = ref_vel[a] + k1[a] * ( -alpha (p[a] - ref[a])
                                    - sum_j a_ij ((p[a] - p_j[a]) - (ref[a] - ref_j[a])) )

    over the n neighbours heard whose last message is fresh (received, age <= max_age), each
    weight discounted by its message's age: a_ij / (1 + age_rate age) (age_rate 0: a_ij).  With
    BUSR_MESSAGE_POSITION the message is p_j as sent; with BUSR_MESSAGE_ERROR it is the
    neighbour's own error e_j = p_j - ref_j as sent, and the term is (p[a] - ref[a]) - e_j[a]:
    a delay then no longer biases a moving formation.  (The third line of eq. 23 prints z_rg-di
    for z_rg-refi: a typo, read as the reference.)
    """
    is_error = b.ieq(message, MESSAGE_ERROR)
    one = constants(b).one
    own_error = [b.sub(pos[a], ref[a]) for a in range(3)]

    def neighbour_terms(j: int, acc: list[Value]) -> list[Value]:
        # per neighbour, for the three axes: its weight discounted by its message's age
        # (a_ij / 1 = a_ij when age_rate = 0) and whether the message counts
        w = b.mul(weights[j], b.div(one, b.add(one, b.mul(age_rate, age[j]))))
        counts = fresh(b, max_age, age[j], valid[j])
        terms = []
        for a in range(3):
            q = neighbour_msg[j][a]
            rel_pos = b.sub(b.sub(pos[a], q), b.sub(ref[a], neighbour_ref[j][a]))
            rel_err = b.sub(own_error[a], q)
            rel = b.select(is_error, rel_err, rel_pos)
            terms.append(b.select(counts, b.sub(acc[a], b.mul(w, rel)), acc[a]))
        return terms

    acc = b.fori(n, neighbour_terms, [b.neg(b.mul(alpha, own_error[a])) for a in range(3)])
    return [b.add(ref_vel[a], b.mul(k1[a], acc[a])) for a in range(3)]


@block
def fresh_count(b: Backend, max_age: Value, n: int, age: Sequence[Value], valid: Sequence[int]) -> int:
    """How many of the n neighbours heard eq. 23 uses (their last message is fresh)."""
    return b.fori(n, lambda j, used: b.iadd(used, b.select(fresh(b, max_age, age[j], valid[j]), 1, 0)), 0)
