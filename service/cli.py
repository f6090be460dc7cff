"""`celldepth`: serve, complete, plan, bench (the service side; no torch).

Each subcommand lives in its own module, which provides
``add_arguments(parser: argparse.ArgumentParser) -> None`` and
``run(args: argparse.Namespace) -> int``. Modules are imported lazily so that
``celldepth complete`` (the SDK) does not pay for onnxruntime.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from types import ModuleType

# What a subcommand needs beyond the base install (the SDK), for the error message.
EXTRAS = {"serve": "serve", "bench": "serve"}
# subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "serve": ("celldepth.serve", "run the REST + gRPC service over one engine"),
    "complete": (
        "celldepth.client.cli_complete",
        "send an image + contacts to a server, save the depth map",
    ),
    "plan": ("celldepth.client.cli_plan", "ask a server where to place contacts"),
    "bench": (
        "celldepth.bench.cli",
        "benchmark stages, end-to-end latency and load on this machine",
    ),
}


def build_parser(argv: list[str]) -> tuple[argparse.ArgumentParser, argparse.Namespace | None]:
    parser = argparse.ArgumentParser(prog="celldepth", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    if not argv or argv[0] not in COMMANDS:
        return parser, None
    module = _import(argv[0])
    cmd = argparse.ArgumentParser(prog=f"celldepth {argv[0]}", description=COMMANDS[argv[0]][1])
    module.add_arguments(cmd)
    return cmd, cmd.parse_args(argv[1:])


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser, args = build_parser(argv)
    if args is None:
        parser.print_help()
        return 0 if not argv or argv[0] in ("-h", "--help") else 2
    return int(_import(argv[0]).run(args) or 0)


def _import(command: str) -> ModuleType:
    """The subcommand's module; SystemExit(2) naming the extra to install if one is missing."""
    try:
        return importlib.import_module(COMMANDS[command][0])
    except ModuleNotFoundError as exc:
        extra = EXTRAS.get(command)
        if extra is None or (exc.name or "").startswith("celldepth"):
            raise
        print(
            f"celldepth {command}: needs {exc.name!r}, which the client-only install lacks; "
            f'install the server: pip install "celldepth[{extra}]"',
            file=sys.stderr,
        )
        raise SystemExit(2) from None


if __name__ == "__main__":
    raise SystemExit(main())
