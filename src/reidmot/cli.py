"""Command line: ``reidmot <command>``. A thin layer over the library.

Commands are registered by the packages that own them (each module exposes ``register(subparsers)``),
so this file stays small: ``track``, ``eval``, ``run``, ``demo`` (tracking/eval), ``sim`` (simulator),
``detect`` (LiDAR detector), ``reid`` (ReID training/evaluation/export/benchmarks), ``study``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# module path → registers one or more sub-commands
_COMMAND_MODULES = (
    "reidmot.commands.tracking",
    "reidmot.data.sim.cli",
    "reidmot.detection.cli",
    "reidmot.reid.cli",
    "reidmot.study.cli",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="reidmot", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for mod_name in _COMMAND_MODULES:
        try:
            mod = importlib.import_module(mod_name)
        except ModuleNotFoundError as err:
            # an optional command whose module (or its heavy dependency) is not installed
            if err.name and (mod_name.startswith(err.name) or err.name in ("torch", "torchvision", "onnxruntime")):
                continue
            raise
        mod.register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
    except (FileNotFoundError, ValueError) as err:
        print(f"reidmot {args.command}: error: {err}", file=sys.stderr)
        return 2
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
