"""Campaigns on Dask distributed: chunks of runs as tasks, on a LocalCluster or a real cluster.

``run_campaign`` submits one task per chunk (``campaign.engine.run_chunk``) to a
``distributed.Client`` (a ``LocalCluster`` of ``workers`` single-threaded processes by
default, or the scheduler at ``scheduler``), adds up the chunk results as they come back and
reports the runs done.  Workers build the C they need or take it from the content-hashed cache
(``$BUSR_CACHE``: give every worker of a real cluster a cache of its own or a shared one).
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

from busr.errors import ConfigError
from campaign.engine import combine, run_chunk

DEFAULT_CHUNK = 50  # runs per task: the runs of one numeric in a task step together
CONNECT_TIMEOUT = 5.0  # s: a scheduler that does not answer a TCP connect by then is refused
DASK_PORT = 8786  # the scheduler's default port


def check_scheduler(address: str, timeout: float = CONNECT_TIMEOUT) -> None:
    """Refuse, in at most ``timeout`` seconds, a ``tcp://HOST[:PORT]`` scheduler that nothing
    listens at (one-line ``ConfigError``), instead of Dask's 30 s of retries and a traceback.
    Other protocols (tls, inproc, ucx) are left to Dask."""

    scheme, _, rest = address.partition("://")
    if scheme != "tcp":
        return
    host, _, port_text = rest.rpartition(":") if ":" in rest else (rest, "", str(DASK_PORT))
    port = int(port_text)
    if not 0 < port < 65536:
        raise ConfigError(f"scheduler: port {port} of {address} is outside 1..65535")
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as e:
        why = "no answer" if isinstance(e, TimeoutError) else (e.strerror or str(e))
        raise ConfigError(
            f"scheduler: cannot reach {address} within {timeout:g} s ({why}); start one (dask scheduler) "
            "or leave --scheduler out for a LocalCluster"
        ) from None


def chunks(runs: int, size: int) -> list[list[int]]:
    return [list(range(s, min(runs, s + size))) for s in range(0, runs, size)]


def connect(client_class: Callable[..., Any], address: str) -> Any:
    """A ``distributed.Client`` of the scheduler at ``address``: something that listens there but
    does not speak Dask's protocol (or answers too late) is a one-line ``ConfigError``."""

    check_scheduler(address)
    done: dict[str, Any] = {}

    def start() -> None:  # Dask's handshake read has no timeout of its own: a silent peer hangs it
        try:
            done["client"] = client_class(address, timeout=f"{CONNECT_TIMEOUT:g}s")
        except Exception as e:  # noqa: BLE001 - whatever the far end sent, the address is the fault
            done["error"] = e

    t = threading.Thread(target=start, daemon=True, name="busr-dask-connect")
    t.start()
    t.join(2 * CONNECT_TIMEOUT)
    if "client" in done:
        return done["client"]
    why = type(done["error"]).__name__ if "error" in done else f"no handshake in {2 * CONNECT_TIMEOUT:g} s"
    raise ConfigError(
        f"scheduler: {address} answered but not as a Dask scheduler ({why}); check the address and port"
    )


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
        client = connect(Client, scheduler)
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
