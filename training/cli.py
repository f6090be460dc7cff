"""`celldepth-train`: simulate, split, train, recipe, export, evaluate, card, retag, calibrate….

Each subcommand lives in its own module, which provides
``add_arguments(parser: argparse.ArgumentParser) -> None`` and
``run(args: argparse.Namespace) -> int``: it parses into the stage's typed config and calls
the stage's function, which other stages call directly. Modules are imported lazily so that
``celldepth-train simulate`` does not pay for importing torch.
"""

from __future__ import annotations

import argparse
import importlib

# subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": (
        "celldepth.training.sim.cli",
        "generate a synthetic dataset (images, contacts, depth)",
    ),
    "show": ("celldepth.training.eval.show", "draw image | true height | contacts for one sample"),
    "split": (
        "celldepth.training.data.split_cli",
        "write a dataset's train / validation split file",
    ),
    "train": (
        "celldepth.training.loop.train",
        "train the network from contacts only (weak supervision)",
    ),
    "adapt": (
        "celldepth.training.adapt.cli",
        "fine-tune a shipped model on a rig's captures, guarded",
    ),
    "recipe": (
        "celldepth.training.recipe",
        "regenerate data, train, export: the reproducible model",
    ),
    "export": (
        "celldepth.training.export.onnx",
        "export a checkpoint to ONNX with the NSPN unrolled",
    ),
    "evaluate": (
        "celldepth.training.eval.evaluate_cli",
        "Table I/II and baseline comparison on a dataset",
    ),
    "card": (
        "celldepth.training.eval.card",
        "rewrite a model card from an existing evaluation report",
    ),
    "testset": (
        "celldepth.training.eval.testset_cli",
        "freeze, verify, list and make the named test sets",
    ),
    "retag": (
        "celldepth.training.export.retag",
        "change an exported model's serving metadata, weights untouched",
    ),
    "calibrate": (
        "celldepth.training.tuning.calibrate_cli",
        "fit the uncertainty calibration on a dev set's held-out contacts",
    ),
}


def build_parser(argv: list[str]) -> tuple[argparse.ArgumentParser, argparse.Namespace | None]:
    parser = argparse.ArgumentParser(prog="celldepth-train", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    if not argv or argv[0] not in COMMANDS:
        return parser, None
    module = importlib.import_module(COMMANDS[argv[0]][0])
    cmd = argparse.ArgumentParser(
        prog=f"celldepth-train {argv[0]}", description=COMMANDS[argv[0]][1]
    )
    module.add_arguments(cmd)
    return cmd, cmd.parse_args(argv[1:])


def command_words(argv: list[str] | None) -> list[str]:
    """``argv`` (None: argparse reads the process's arguments) as [COMMAND, its arguments…]."""
    head = argparse.ArgumentParser(add_help=False)
    head.add_argument("command", nargs="?")
    head.add_argument("rest", nargs=argparse.REMAINDER)
    known, extra = head.parse_known_args(argv)
    return [known.command, *known.rest] if known.command else extra


def main(argv: list[str] | None = None) -> int:
    argv = command_words(argv)
    parser, args = build_parser(argv)
    if args is None:
        parser.print_help()
        return 0 if not argv or argv[0] in ("-h", "--help") else 2
    module = importlib.import_module(COMMANDS[argv[0]][0])
    return int(module.run(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
