"""The `stereocalib` command line: one module per subcommand, each with ``register(subparsers)``.

Every subcommand module defines ``register(subparsers)`` which adds its parser and sets ``func`` (called
with the parsed args, returning an exit code). User errors (:class:`StereocalibError`, unreadable files)
print one line on stderr and exit with code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from stereocalib._version import __version__
from stereocalib.errors import StereocalibError

#: The extra that installs each optional top-level package a command may import (pyproject.toml).
EXTRA_OF = {
    "torch": "torch",
    "safetensors": "torch",
    "numba": "synth",
    "onnx": "onnx",
    "lightning": "train",
    "tensorboard": "train",
    "pandas": "train",
    "matplotlib": "train",
    "torchvision": "train",
    "skimage": "bench",
    "gradio": "demo",
}
#: The extra each command beyond the core install needs (it names that one, whatever package is missing first).
COMMAND_EXTRA = {"generate": "synth", "train": "train", "evaluate": "bench", "benchmark": "bench", "export": "onnx",
                 "serve": "demo"}  # fmt: skip
#: Subcommands in help order; each is the module ``stereocalib.cli.<name>``.
SUBCOMMANDS = ("demo", "generate", "train", "evaluate", "benchmark", "predict", "rectify", "export", "serve")


class StoreOnce(argparse._StoreAction):
    """argparse's plain ``store``, but an option given twice is an error instead of the last one silently winning
    (``--out a --out b``); options meant to repeat say so with ``action="append"``."""

    def __call__(self, parser, namespace, values, option_string=None):
        given = namespace.__dict__.setdefault("_options_given", set())
        if self.dest in given:
            parser.error(f"{'/'.join(self.option_strings)} given twice; give it once")
        given.add(self.dest)
        super().__call__(parser, namespace, values, option_string)


class OneLineParser(argparse.ArgumentParser):
    """argparse with the project's error style: one line on stderr naming the command, exit code 2; an option
    given twice is refused (:class:`StoreOnce`)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.register("action", None, StoreOnce)
        self.register("action", "store", StoreOnce)

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see `{self.prog} --help`)\n")


def add_backend(parser: argparse.ArgumentParser) -> None:
    """The ``--backend`` option of the commands that calibrate (checked by :meth:`Calibrator.load`)."""
    parser.add_argument(
        "--backend",
        metavar="onnx|torch",
        help="what runs the network: onnx (ONNX Runtime, the core install) or torch (the [torch] extra); "
        "default: the fastest available (onnx on the CPU for a shipped model, torch for a checkpoint)",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="stereocalib",
        description="Targetless stereo rig calibration from the images alone.",
    )
    parser.add_argument("--version", action="version", version=f"stereocalib {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f"stereocalib.cli.{name}")
        except ModuleNotFoundError as e:
            if e.name != f"stereocalib.cli.{name}":
                raise
            continue  # not built yet (see the issue tracker); no placeholder output
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except StereocalibError as e:
        return fail(args.command, str(e))
    except ModuleNotFoundError as e:  # an optional package this command needs: name the extra that installs it
        package = (e.name or "").split(".")[0]
        if package not in EXTRA_OF:
            raise
        extra = COMMAND_EXTRA.get(args.command, EXTRA_OF[package])
        return fail(args.command, f"needs {package}, which is not installed here: pip install 'stereocalib[{extra}]'")
    except BrokenPipeError:  # stdout closed early (`... | head`): nothing more to say, and nowhere to say it
        sys.stderr.close()
        return 141
    except OSError as e:  # the environment refused (unwritable --out, full disk, read-only filesystem, ...)
        return fail(args.command, os_error_message(e))
    except KeyboardInterrupt:
        print(f"stereocalib {args.command}: interrupted", file=sys.stderr)
        return 130


def os_error_message(e: OSError) -> str:
    """One line for an operating-system error: the path, what went wrong, and what to do."""
    where = e.filename if e.filename is not None else "a file"
    reason = e.strerror or type(e).__name__
    hint = {
        "PermissionError": "choose a folder you can write to",
        "FileExistsError": "remove it or choose another path",
        "NotADirectoryError": "a parent of that path is a file, not a folder; choose another path",
        "IsADirectoryError": "that path is a folder; give a file name",
        "FileNotFoundError": "check the path",
    }.get(type(e).__name__, "check the path and the disk")
    return f"{where}: {reason}; {hint}"


def fail(command: str, message: str) -> int:
    """Print the one-line error of a user error and return its exit code, 2."""
    line = " ".join(message.split())  # one line, whatever the message held
    print(f"stereocalib {command}: error: {line}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
