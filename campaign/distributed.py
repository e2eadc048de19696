"""Campaigns on Dask distributed: chunks of runs as tasks, on a LocalCluster or a real cluster.

``run_campaign`` submits one task per chunk (``campaign.engine.run_chunk``) to a
``distributed.Client`` (a ``LocalCluster`` of ``workers`` single-threaded processes by
default, or the scheduler at ``scheduler``), adds up the chunk results as they come back and
reports the runs done.  Workers build the C they need or take it from the content-hashed cache
(``$BUSR_CACHE``: give every worker of a real cluster a cache of its own or a shared one).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any

from campaign.engine import combine, run_chunk

DEFAULT_CHUNK = 50  # runs per task: the runs of one numeric in a task step together


def chunks(runs: int, size: int) -> list[list[int]]:
    return [list(range(s, min(runs, s + size))) for s in range(0, runs, size)]


def run_campaign(
    runs: int,
    seed: int,
    *,
    chunk: int = DEFAULT_CHUNK,
    scheduler: str | None = None,
    workers: int = 2,
    coverage: bool = False,
    max_steps: int | None = None,
    shrink: bool = True,
    perturb: Mapping[str, int] | None = None,
    on_runs: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Every run of campaign ``seed``, combined (``campaign.engine.combine``), plus the wall
    time and where it ran."""
    from distributed import Client, LocalCluster, as_completed

    t0 = time.perf_counter()
    cluster = None
    if scheduler:
        client = Client(scheduler, timeout="30s")
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=40)  # fmt: skip
        client = Client(cluster)
    total: dict[str, Any] | None = None
    try:
        parts = chunks(runs, chunk)
        futures = {
            client.submit(run_chunk, seed, part, coverage=coverage, max_steps=max_steps, shrink=shrink,
                          perturb=dict(perturb or {}), pure=False): len(part)
            for part in parts
        }  # fmt: skip
        for fut in as_completed(futures):
            total = combine(total, fut.result())
            if on_runs is not None:
                on_runs(futures[fut])
        where = scheduler or f"LocalCluster, {workers} workers"
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    assert total is not None
    total["seed"] = seed
    total["cluster"] = where
    total["wall_seconds"] = round(time.perf_counter() - t0, 3)
    total.pop("seconds", None)
    return total
