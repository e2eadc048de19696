"""Worst-case stack depth from GCC's ``-fstack-usage`` call graph (``-fcallgraph-info=su``).

Each object's ``.ci`` file (VCG) lists its functions with their frame size and their calls;
the deepest path from an entry point is the sum of the frames along it.  Functions without a
frame size (library code such as memcpy, or calls through pointers) are reported, not guessed.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

_NODE = re.compile(r'node:\s*\{\s*title:\s*"([^"]+)"\s*label:\s*"([^"]*)"')
_EDGE = re.compile(r'edge:\s*\{\s*sourcename:\s*"([^"]+)"\s*targetname:\s*"([^"]+)"')
_BYTES = re.compile(r"(\d+) bytes \(([^)]*)\)")


@dataclass
class CallGraph:
    frame: dict[str, int] = field(default_factory=dict)  # function -> own frame (bytes)
    qualifier: dict[str, str] = field(default_factory=dict)  # "static", "dynamic,bounded", ...
    calls: dict[str, set[str]] = field(default_factory=dict)

    @classmethod
    def read(cls, files: list[Path]) -> CallGraph:
        g = cls()
        for p in files:
            text = p.read_text(encoding="utf-8", errors="replace")
            for title, label in _NODE.findall(text):
                m = _BYTES.search(label)
                if m:
                    g.frame[_name(title)] = int(m.group(1))
                    g.qualifier[_name(title)] = m.group(2)
            for src, dst in _EDGE.findall(text):
                g.calls.setdefault(_name(src), set()).add(_name(dst))
        return g

    def deepest(self, entry: str) -> tuple[int, list[str], list[str]]:
        """(bytes, the deepest call path from ``entry``, functions on any path with no frame size)."""
        memo: dict[str, tuple[int, list[str]]] = {}
        unknown: set[str] = set()

        def walk(f: str, active: frozenset[str]) -> tuple[int, list[str]]:
            if f in memo:
                return memo[f]
            if f in active:
                raise ValueError(f"recursion through {f}: the stack depth is unbounded")
            if f not in self.frame:
                unknown.add(f)
            best: tuple[int, list[str]] = (0, [])
            for callee in sorted(self.calls.get(f, ())):
                d = walk(callee, active | {f})
                if d[0] > best[0]:
                    best = d
            res = (self.frame.get(f, 0) + best[0], [f, *best[1]])
            memo[f] = res
            return res

        depth, path = walk(entry, frozenset())
        return depth, path, sorted(unknown)


def _name(title: str) -> str:
    """``file.c:func`` (static functions) -> ``func``."""
    return title.rsplit(":", 1)[-1]
