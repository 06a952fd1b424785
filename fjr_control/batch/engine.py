"""Where batches run: in this process (the default), or on a Dask distributed cluster.

``evaluate`` cuts the members into the same chunks wherever they run (by
``group_key``, then at most ``chunk`` members, in the order given), so a
result never depends on where it was computed: a chunk is the same batch,
the same arithmetic, in-process or on a worker. With ``scheduler`` (an
address such as ``tcp://host:8786``) each chunk is one task of a
``distributed.Client``; the results come back in the members' order.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from fjr_control.batch.loop import Member, MemberResult, batchable, group_key, run_members
from fjr_control.core.errors import InvalidArgumentError

DEFAULT_CHUNK = 2000  # members per batch: past ~1000 the cost per member no longer falls (bench/batch_loop.py)


def chunks(members: Sequence[Member], *, chunk: int) -> list[list[int]]:
    """Indices of ``members`` in batches: one group each, at most ``chunk`` long; members run alone one per chunk."""
    if chunk < 1:
        raise InvalidArgumentError(f"chunk must be >= 1, got {chunk}")
    groups: dict[tuple[Any, ...], list[int]] = {}
    alone: list[list[int]] = []
    for i, member in enumerate(members):
        if batchable(member):
            groups.setdefault(group_key(member), []).append(i)
        else:
            alone.append([i])
    out = [indices[j : j + chunk] for indices in groups.values() for j in range(0, len(indices), chunk)]
    return out + alone


def _run_chunk(members: list[Member], duration: float, window: float, diverge_error: float) -> list[MemberResult]:
    return run_members(members, duration=duration, window=window, diverge_error=diverge_error)


def evaluate(
    members: Sequence[Member],
    *,
    duration: float,
    window: float,
    diverge_error: float = 1.0,
    scheduler: str | None = None,
    chunk: int = DEFAULT_CHUNK,
) -> list[MemberResult]:
    """The figures of every member, in order; on the cluster at ``scheduler`` if given."""
    parts = chunks(members, chunk=chunk)
    jobs = [[members[i] for i in part] for part in parts]
    if scheduler is None:
        outputs = [_run_chunk(job, duration, window, diverge_error) for job in jobs]
    else:
        outputs = _on_cluster(scheduler, jobs, duration=duration, window=window, diverge_error=diverge_error)
    results: list[MemberResult | None] = [None] * len(members)
    for part, output in zip(parts, outputs, strict=True):
        for i, result in zip(part, output, strict=True):
            results[i] = result
    return [r for r in results if r is not None]


def _on_cluster(
    scheduler: str, jobs: list[list[Member]], *, duration: float, window: float, diverge_error: float
) -> list[list[MemberResult]]:
    # Imported here: distributed costs a second at import, and only a cluster run needs it.
    from distributed import Client  # noqa: PLC0415

    try:
        client = Client(scheduler, timeout="10s", set_as_default=False)  # type: ignore[no-untyped-call]
    except (OSError, TimeoutError, ValueError) as exc:
        raise InvalidArgumentError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from exc
    try:
        futures = [client.submit(_run_chunk, job, duration, window, diverge_error, pure=False) for job in jobs]
        gathered: list[list[MemberResult]] = client.gather(futures)  # type: ignore[no-untyped-call]
        return gathered
    finally:
        client.close()  # type: ignore[no-untyped-call]
