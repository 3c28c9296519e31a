"""``woodgen`` command: one subcommand a module (``cmd_<name>.py``), each with
``register(subparsers)`` that adds its parser and sets ``func``.

Input errors print one line ``woodgen: error: ...`` on stderr and exit 2; no
traceback reaches the user.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from woodgen.errors import WoodgenError

COMMANDS = ("species", "preview", "simulate", "generate", "batch", "validate", "render")
EXIT_INPUT = 2


class UsageError(Exception):
    pass


class Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line and exit status 2."""

    def error(self, message):  # noqa: D401 - argparse API
        prog = self.prog.removeprefix("woodgen").strip()
        raise UsageError(f"{prog}: {message}" if prog else message)


def build_parser() -> Parser:
    from woodgen import __version__

    parser = Parser(prog="woodgen", description="Procedural aged-wood log assets.")
    parser.add_argument("--version", action="version", version=f"woodgen {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"woodgen_cli.cmd_{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"woodgen_cli.cmd_{name}":
                continue
            raise
        mod.register(sub)
    return parser


def one_line(text) -> str:
    """``text`` safe to print as one line: control characters (a newline in a
    file name, an escape sequence) are shown escaped (``\\n``, ``\\x1b``)."""
    text = str(text)
    if all(c.isprintable() for c in text):
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def _raise_interrupted(signum, frame):
    from woodgen.errors import Interrupted

    raise Interrupted(signum)


def _signal_name(signum: int) -> str:
    import signal

    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    import signal
    import threading

    previous = None
    if threading.current_thread() is threading.main_thread():
        # Render farms stop jobs with SIGTERM (then SIGKILL): handled like Ctrl-C,
        # so partial work is removed and the exit status is 128 + 15.
        previous = signal.signal(signal.SIGTERM, _raise_interrupted)
    try:
        return _main(argv)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _main(argv: list[str]) -> int:
    import signal

    try:
        parser = build_parser()
        if not argv:
            argv = ["generate"] if _has_command(parser, "generate") else ["--help"]
        args = parser.parse_args(argv)
        if not getattr(args, "func", None):
            parser.print_help()
            return EXIT_INPUT
        return int(args.func(args) or 0)
    except (UsageError, WoodgenError) as exc:
        print(f"woodgen: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_INPUT
    except BrokenPipeError:
        # Output piped into `head` and closed early: not an error worth a traceback.
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        detail = getattr(exc, "detail", "")
        print(f"woodgen: interrupted ({_signal_name(signum)}){': ' + one_line(detail) if detail else ''}",
              file=sys.stderr)
        return 128 + int(signum)
    except MemoryError as exc:
        advice = str(exc) if str(exc).startswith("try ") else "try fewer --nodes or a smaller --texture-size"
        print(f"woodgen: error: out of memory ({advice})", file=sys.stderr)
        return 1
    except OSError as exc:  # an I/O failure no stage turned into a WoodgenError
        import os

        if os.environ.get("WOODGEN_DEBUG"):
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        why = exc.strerror or (os.strerror(exc.errno) if exc.errno else str(exc))
        print(f"woodgen: error: {one_line(where + why)}", file=sys.stderr)
        return 1
    except Exception as exc:  # noqa: BLE001 - a bug or numerical failure: one line, not a traceback
        import os

        from woodgen.io import error_text

        if os.environ.get("WOODGEN_DEBUG"):
            raise
        msg = error_text(exc)
        print(f"woodgen: error: internal error ({one_line(msg)}); "
              f"rerun with WOODGEN_DEBUG=1 for the traceback", file=sys.stderr)
        return 1


def _has_command(parser, name) -> bool:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return name in action.choices
    return False


if __name__ == "__main__":
    raise SystemExit(main())
