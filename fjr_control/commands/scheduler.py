"""The options of ``fjr tune`` and ``fjr sweep`` that choose where batches run and how the client proves itself.

``--scheduler ADDRESS`` sends the batches to a Dask distributed scheduler; the
certificates are those of ``dask scheduler`` and ``dask worker``
(``--tls-ca-file``, ``--tls-cert``, ``--tls-key``), for a ``tls://`` address.
Without them a ``tls://`` client takes Dask's own configuration
(``distributed.comm.tls.*``). A plain ``tcp://`` scheduler off this machine
gets a one-line warning on stderr: anyone who reaches it runs code on every
worker.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from fjr_control.batch.engine import exposure_warning, tls_security
from fjr_control.core.errors import InvalidArgumentError

TLS_OPTIONS = ("tls_ca_file", "tls_cert", "tls_key")


def add_scheduler_options(parser: argparse.ArgumentParser) -> None:
    """``--scheduler`` and the three TLS files, named as Dask's own command line names them."""
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="Dask distributed scheduler, e.g. tls://10.0.0.5:8786 (with the --tls-* files); default in-process",
    )
    parser.add_argument("--tls-ca-file", type=Path, metavar="PEM", help="CA certificate of the cluster (tls://)")
    parser.add_argument("--tls-cert", type=Path, metavar="PEM", help="this client's certificate, signed by that CA")
    parser.add_argument("--tls-key", type=Path, metavar="PEM", help="this client's private key (if not in --tls-cert)")


def cluster_from_args(args: argparse.Namespace) -> tuple[str | None, Any]:
    """(scheduler address or None, ``distributed.Security`` or None) from the options; warns of a plain tcp://.

    InvalidArgumentError for TLS files without a scheduler, without both a CA and a certificate, or
    with a scheduler that is not ``tls://``.
    """
    scheduler: str | None = args.scheduler
    given = [name for name in TLS_OPTIONS if getattr(args, name) is not None]
    if scheduler is None:
        if given:
            raise InvalidArgumentError("--tls-ca-file, --tls-cert and --tls-key need --scheduler tls://HOST:PORT")
        return None, None
    security = None
    if given:
        if args.tls_ca_file is None or args.tls_cert is None:
            raise InvalidArgumentError("a TLS scheduler needs both --tls-ca-file and --tls-cert (and --tls-key)")
        if not scheduler.lower().startswith("tls://"):
            raise InvalidArgumentError(f"--tls-* files are for a tls:// scheduler, got {scheduler}")
        security = tls_security(ca_file=args.tls_ca_file, cert=args.tls_cert, key=args.tls_key)
    warning = exposure_warning(scheduler)
    if warning is not None:
        print(f"fjr: warning: {warning}", file=sys.stderr)
    return scheduler, security
