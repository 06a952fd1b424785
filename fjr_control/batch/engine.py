"""Where batches run: in this process (the default), or on a Dask distributed cluster.

``evaluate`` cuts the members into the same chunks wherever they run (by
``group_key``, then at most ``chunk`` members, in the order given), so a
result never depends on where it was computed: a chunk is the same batch,
the same arithmetic, in-process or on a worker. With ``scheduler`` (an
address such as ``tls://10.0.0.5:8786``) each chunk is one task of a
``distributed.Client``; the results come back in the members' order.

Who may use the cluster: a Dask scheduler runs whatever a client sends it on
every worker, so a scheduler reachable by others must be ``tls://`` with
certificates (mutual TLS: the scheduler, the workers and this client each
prove themselves with a certificate signed by the cluster's CA).
``security`` is that client side, a ``distributed.Security`` (see
:func:`tls_security`); without it the client takes Dask's own configuration
(``distributed.comm.tls.*`` in ``~/.config/dask/*.yaml`` or the
``DASK_DISTRIBUTED__COMM__TLS__*`` variables), as ``dask worker`` does.
:func:`exposure_warning` names a plain ``tcp://`` scheduler off this machine.
"""

from __future__ import annotations

import ipaddress
from collections.abc import Sequence
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from fjr_control.batch.loop import Member, MemberResult, batchable, group_key, run_members
from fjr_control.core.errors import InvalidArgumentError

DEFAULT_CHUNK = 2000  # members per batch: past ~1000 the cost per member no longer falls (bench/batch_loop.py)


def _scheme_and_host(address: str) -> tuple[str, str]:
    """(scheme, host) of a Dask address; no scheme is tcp, as Dask reads it."""
    scheme, sep, _ = address.partition("://")
    if not sep:
        scheme, address = "tcp", f"tcp://{address}"
    try:
        host = urlsplit(address).hostname or ""
    except ValueError as exc:
        raise InvalidArgumentError(f"not a Dask scheduler address: {address!r}") from exc
    return scheme.lower(), host


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and the loopback addresses (127.0.0.0/8, ::1); a name is not resolved."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: it may be anywhere


def exposure_warning(address: str) -> str | None:
    """One line when ``address`` is a plain (unauthenticated, unencrypted) tcp:// scheduler off loopback."""
    scheme, host = _scheme_and_host(address)
    if scheme != "tcp" or is_loopback(host):
        return None
    return (
        f"the Dask scheduler {address} takes plain tcp:// off this machine: anyone who reaches it runs code on "
        "every worker; use a tls:// scheduler with certificates (--tls-ca-file, --tls-cert, --tls-key; doc/tuning.md)"
    )


def tls_security(*, ca_file: Path, cert: Path, key: Path | None = None) -> Any:
    """The client side of a mutual-TLS Dask cluster: ``distributed.Security`` with encryption required.

    ``ca_file``: the CA that signed the scheduler's and workers' certificates; ``cert``/``key``: this
    client's certificate and private key (``key`` None: in the ``cert`` file).
    """
    for label, path in (("--tls-ca-file", ca_file), ("--tls-cert", cert), ("--tls-key", key)):
        if path is not None and not path.is_file():
            raise InvalidArgumentError(f"{label} {path}: no such file")
    from distributed.security import Security  # noqa: PLC0415  (a second to import; only a cluster run needs it)

    return Security(  # type: ignore[no-untyped-call]
        tls_ca_file=str(ca_file),
        tls_client_cert=str(cert),
        tls_client_key=None if key is None else str(key),
        require_encryption=True,
    )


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
    security: Any = None,
    chunk: int = DEFAULT_CHUNK,
) -> list[MemberResult]:
    """The figures of every member, in order; on the cluster at ``scheduler`` if given.

    ``security``: a ``distributed.Security`` for the scheduler (None: Dask's configuration).
    """
    parts = chunks(members, chunk=chunk)
    jobs = [[members[i] for i in part] for part in parts]
    if scheduler is None:
        outputs = [_run_chunk(job, duration, window, diverge_error) for job in jobs]
    else:
        outputs = _on_cluster(
            scheduler, jobs, security=security, duration=duration, window=window, diverge_error=diverge_error
        )
    results: list[MemberResult | None] = [None] * len(members)
    for part, output in zip(parts, outputs, strict=True):
        for i, result in zip(part, output, strict=True):
            results[i] = result
    return [r for r in results if r is not None]


def _on_cluster(
    scheduler: str,
    jobs: list[list[Member]],
    *,
    security: Any,
    duration: float,
    window: float,
    diverge_error: float,
) -> list[list[MemberResult]]:
    # Imported here: distributed costs a second at import, and only a cluster run needs it.
    from distributed import Client  # noqa: PLC0415

    scheme, _ = _scheme_and_host(scheduler)
    if security is not None and getattr(security, "require_encryption", False) and scheme != "tls":
        raise InvalidArgumentError(f"TLS certificates were given but the scheduler {scheduler} is not tls://")
    try:
        client = Client(  # type: ignore[no-untyped-call]
            scheduler, security=security, timeout="10s", set_as_default=False
        )
    except TypeError as exc:  # what Dask raises for tls:// without certificates (none given, none configured)
        raise InvalidArgumentError(
            f"the scheduler {scheduler} needs TLS certificates: --tls-ca-file, --tls-cert, --tls-key, "
            "or distributed.comm.tls in Dask's configuration"
        ) from exc
    except (OSError, TimeoutError, ValueError) as exc:
        reason = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise InvalidArgumentError(f"cannot reach the Dask scheduler at {scheduler}: {reason}") from exc
    try:
        futures = [client.submit(_run_chunk, job, duration, window, diverge_error, pure=False) for job in jobs]
        gathered: list[list[MemberResult]] = client.gather(futures)  # type: ignore[no-untyped-call]
        return gathered
    finally:
        client.close()  # type: ignore[no-untyped-call]
