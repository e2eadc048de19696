"""Plain ``bus send`` confirmation: what in a node's status frames counts as "the pair was applied"."""

from __future__ import annotations

from bus.confirm import Heard, PairApplied
from busr.protocol.spec import FAULT_ESTOP, FAULT_TIMEOUT, WD_ACTIVE, WD_EXPIRED, WD_WAITING


def _h(wd: int, fault: int = 0, robot: int = 2) -> Heard:
    return Heard(robot, {"wd_state": wd, "fault": fault})


def test_active_confirms() -> None:
    assert PairApplied()(_h(WD_ACTIVE))


def test_the_timeout_flag_coming_on_confirms_a_pair_whose_100_ms_passed_before_a_status() -> None:
    applied = PairApplied()
    assert not applied(_h(WD_WAITING))  # before the send
    assert applied(_h(WD_EXPIRED, FAULT_TIMEOUT))  # ACTIVE and expired in between
    assert applied(_h(WD_EXPIRED, FAULT_TIMEOUT))  # and it stays confirmed


def test_a_node_that_had_already_timed_out_is_not_confirmed_by_its_old_flag() -> None:
    applied = PairApplied()
    assert not applied(_h(WD_EXPIRED, FAULT_TIMEOUT))  # no earlier status: nothing to compare
    assert not applied(_h(WD_EXPIRED, FAULT_TIMEOUT | FAULT_ESTOP))
    assert applied(_h(WD_ACTIVE, FAULT_TIMEOUT))


def test_each_robot_is_judged_on_its_own_frames() -> None:
    applied = PairApplied()
    assert not applied(_h(WD_WAITING, robot=1))
    assert not applied(_h(WD_EXPIRED, FAULT_TIMEOUT, robot=3))  # robot 3's first status
    assert applied(_h(WD_EXPIRED, FAULT_TIMEOUT, robot=1))
