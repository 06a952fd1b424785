"""``fjr``: the user's command line. Each sub-command lives in fjr_control/commands/.

Errors of the package (FjrError) end the command with one line on stderr and
exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from fjr_control.commands import analyze, demo, export, identify, simulate, sweep, tune
from fjr_control.core.errors import FjrError

# Each module has register(subparsers), which adds its parser and sets ``handler``.
COMMANDS = (simulate, analyze, export, demo, sweep, tune, identify)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fjr", description="fjr_control command line")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for module in COMMANDS:
        module.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # The command as typed (after "fjr"), for outputs that record how they were made (fjr tune).
    args.argv = list(sys.argv[1:] if argv is None else argv)[1:]
    try:
        return int(args.handler(args))
    except FjrError as exc:
        print(f"fjr: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
