"""The messages robots receive, step by step, for runs side by side (lane l: robot i of run r).

Per step k, ``Links.receive`` records what every robot broadcasts at t_k under the position
method (its plant position) and gives, per lane and neighbour slot, the last message received
(payload, age t_k - stamp, received-at-all flag); ``Links.sent_errors`` records what the
controllers computed at step k for the error method (``RobotOutputs.error``).  A run without
``[comms]`` has ideal links: every neighbour's position at t_k, 0 s old, exactly as before the
link model existed.  Which message each link uses at each step is drawn up front
(``busr.scenario.comms.link_table``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from busr.scenario.comms import link_table
from busr.scenario.schema import Config


@dataclass
class Received:
    """(L, K, 3) payloads, (L, K) ages (s) and (L, K) received flags (1/0) of every slot."""

    payload: np.ndarray
    age: np.ndarray
    valid: np.ndarray


class Links:
    """The link models of runs ``cfgs`` (lanes in run order)."""

    def __init__(self, cfgs: Sequence[Config]) -> None:
        self.cfgs = list(cfgs)
        counts = [c.n for c in self.cfgs]
        start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.lanes = int(start[-1])
        nbrs = [[int(s + j) for j in c.neighbours(i)] for c, s in zip(self.cfgs, start, strict=False)
                for i in range(c.n)]  # fmt: skip
        self.k_slots = max((len(x) for x in nbrs), default=0)
        self.nbr = np.full((self.lanes, self.k_slots), -1, dtype=np.int64)
        for lane, row in enumerate(nbrs):
            self.nbr[lane, : len(row)] = row
        self._slots()
        self.active = any(c.comms is not None for c in self.cfgs)
        self.wants_errors = any(c.comms is not None and c.comms.method == "error" for c in self.cfgs)
        if not self.active:
            return
        steps = max(c.steps for c in self.cfgs)
        self.pos_hist = np.zeros((steps, self.lanes, 3))
        self.err_hist = np.zeros((steps, self.lanes, 3)) if self.wants_errors else self.pos_hist
        parts = []
        for c, s in zip(self.cfgs, start, strict=False):
            if c.comms is None:
                continue
            t = link_table(c.comms, c.hears, c.step, c.steps)
            sent = np.full((len(t.slot), steps), -1, dtype=np.int64)
            sent[:, : c.steps] = t.sent
            err = np.full(len(t.slot), c.comms.method == "error")
            parts.append((t.receiver + s, t.slot, t.sender + s, sent, err, np.full(len(t.slot), c.step)))
        cat = [np.concatenate(col) for col in zip(*parts, strict=True)]
        self.recv, self.slot, self.send, self.sent, self.uses_error, self.h = cat

    def _slots(self) -> None:
        """What every step's ideal messages need of ``nbr``: used slots, their senders."""
        self._used = self.nbr >= 0
        self._all_used = bool(self._used.all())
        self._sender = np.where(self._used, self.nbr, 0)
        self._valid = self._used.astype(np.int64)

    def receive(self, k: int, pos: np.ndarray) -> Received:
        """Step k: record the positions (L, 3) broadcast at t_k, return every slot's last message
        (fresh arrays: fault injection may edit them)."""
        payload = pos[self._sender]
        if not self._all_used:
            payload[~self._used] = 0.0
        age = np.zeros(self.nbr.shape)
        valid = self._valid.copy()
        if self.active and len(self.slot):
            self.pos_hist[k] = pos
            s = self.sent[:, k]
            ok = s >= 0
            sc = np.maximum(s, 0)
            msg = np.where(
                self.uses_error[:, None], self.err_hist[sc, self.send], self.pos_hist[sc, self.send]
            )
            payload[self.recv, self.slot] = np.where(ok[:, None], msg, 0.0)
            age[self.recv, self.slot] = np.where(ok, (k - sc) * self.h, 0.0)
            valid[self.recv, self.slot] = ok
        return Received(payload, age, valid)

    def sent_errors(self, k: int, error: np.ndarray) -> None:
        """Record the errors (L, 3) the controllers computed at step k (the error method's messages)."""
        if self.wants_errors:
            self.err_hist[k] = error

    def keep(self, lanes: np.ndarray, keep: Sequence[int]) -> None:
        """Keep only runs ``keep`` (ascending), whose lanes are ``lanes``."""
        remap = np.full(self.lanes, -1, dtype=np.int64)
        remap[lanes] = np.arange(len(lanes))
        self.cfgs = [self.cfgs[r] for r in keep]
        self.lanes = len(lanes)
        self.nbr = np.where(self.nbr[lanes] >= 0, remap[np.maximum(self.nbr[lanes], 0)], -1)
        self._slots()
        if not self.active:
            return
        self.pos_hist = self.pos_hist[:, lanes]
        self.err_hist = self.err_hist[:, lanes] if self.wants_errors else self.pos_hist
        if len(self.slot):
            mine = remap[self.recv] >= 0
            self.recv, self.send = remap[self.recv[mine]], remap[self.send[mine]]
            self.slot, self.sent = self.slot[mine], self.sent[mine]
            self.uses_error, self.h = self.uses_error[mine], self.h[mine]
