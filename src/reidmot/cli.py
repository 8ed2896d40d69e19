"""Command line: ``reidmot <command>``. A thin layer over the library.

Every command lives in ``reidmot.commands.<module>`` (each module exposes ``register(subparsers)``),
so this file stays small: ``track``, ``eval``, ``run``, ``tune``, ``demo`` (tracking/eval), ``sim`` (simulator),
``detect`` (LiDAR detector), ``reid`` (ReID training/evaluation/export/benchmarks), ``study``, ``bag`` (rosbag2
replay/conversion, extra ``bag``) and ``ros2`` (the ROS 2 node, extra ``ros``).
Building the parser imports no torch (``reidmot --help`` stays fast); a command imports what it needs when it runs.
Errors are one line on stderr with exit code 2; Ctrl-C is one line with exit code 130.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# module path → registers one or more sub-commands; the names are listed so that a command whose
# heavy dependency (torch) is missing still shows up and explains how to install it
_COMMAND_MODULES = {
    "reidmot.commands.tracking": ("track", "eval", "run", "tune", "demo"),
    "reidmot.commands.sim": ("sim",),
    "reidmot.commands.detect": ("detect",),
    "reidmot.commands.reid": ("reid",),
    "reidmot.commands.study": ("study",),
    "reidmot.commands.bag": ("bag",),
    "reidmot.commands.ros": ("ros2",),
}
# top-level module of an optional dependency → the extra that installs it
_OPTIONAL_DEPENDENCIES = {"torch": "reid", "torchvision": "reid", "onnxruntime": "reid", "onnx": "reid",
                          "rosbags": "bag", "rclpy": "ros", "rerun": "viz"}


def _missing_dependency(name: str, dependency: str):
    extra = _OPTIONAL_DEPENDENCIES.get(dependency.split(".")[0], "reid")

    def run(args) -> int:
        print(f"reidmot {name}: needs '{dependency}', which is not installed: "
              f"pip install 'reidmot[{extra}]' (from a checkout: pip install -e '.[{extra}]', or make test; "
              "see the README)", file=sys.stderr)
        return 2

    return run


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("reidmot")
    except Exception:  # not installed (PYTHONPATH checkout)
        from reidmot import __version__

        return __version__


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="reidmot", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"reidmot {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for mod_name, names in _COMMAND_MODULES.items():
        try:
            mod = importlib.import_module(mod_name)
            mod.register(sub)
        except ModuleNotFoundError as err:
            if (err.name or "").split(".")[0] not in _OPTIONAL_DEPENDENCIES:
                raise
            for name in names:
                if name not in sub.choices:
                    extra = _OPTIONAL_DEPENDENCIES[err.name.split(".")[0]]
                    # no option parsing (prefix_chars nobody types): any arguments reach the install message
                    p = sub.add_parser(name, help=f"(needs {err.name}: pip install 'reidmot[{extra}]')",
                                       prefix_chars="\x00", add_help=False)
                    p.add_argument("arguments", nargs="*")
                    p.set_defaults(func=_missing_dependency(name, err.name))
    return parser


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split("\n")).strip()
    if isinstance(err, KeyError) or not text:
        text = f"{type(err).__name__}: {text}" if text else type(err).__name__
    return text


def main(argv=None) -> int:
    try:  # logging and the parser import every command module (rclpy among them): a Ctrl-C there is one line too
        from reidmot.log import setup_cli_logging

        setup_cli_logging()
        parser = build_parser()
    except KeyboardInterrupt:
        print("reidmot: interrupted", file=sys.stderr)
        return 130
    args = parser.parse_args(argv)
    try:
        from reidmot.data.lock import command_output_lock

        with command_output_lock(args):  # one writer per --out: a folder in use is refused at once (exit 2)
            rc = args.func(args)
    except ModuleNotFoundError as err:
        if (err.name or "").split(".")[0] not in _OPTIONAL_DEPENDENCIES:
            raise
        from reidmot.commands.common import INSTALL_HINT

        print(f"reidmot {args.command}: needs '{err.name}', which is not installed: {INSTALL_HINT}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        hint = "; rerun with --resume to continue" if hasattr(args, "resume") else ""
        print(f"reidmot {args.command}: interrupted{hint}", file=sys.stderr)
        return 130
    except (OSError, ValueError) as err:  # FileNotFoundError, DataFormatError, UsageError, config errors…
        print(f"reidmot {args.command}: error: {_one_line(err)}", file=sys.stderr)
        return 2
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
