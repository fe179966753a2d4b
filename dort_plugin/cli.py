"""The ``dort`` command: discovers the subcommand modules in :mod:`dort_plugin.commands`.

Errors reach the user as one line, ``dort <command>: error: <message>`` on stderr with exit code 1
(the project's errors name the file, key or sample); ``--debug`` (anywhere on the command line) or
the environment variable ``DORT_DEBUG=1`` shows the full traceback instead.
"""
import argparse
import importlib
import os
import pkgutil
import sys

from dort_plugin import __version__, commands

DEBUG_ENV = "DORT_DEBUG"
EXIT_ERROR = 1
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports Ctrl-C
_EXPECTED = (ValueError, OSError, KeyError, RuntimeError)


def _add_debug_flag(parser: argparse.ArgumentParser, top: bool) -> None:
    """``--debug`` on ``parser`` and every nested subcommand parser.

    The nested ones default to SUPPRESS: a subparser's default would otherwise overwrite a
    ``--debug`` given before the subcommand.
    """
    parser.add_argument("--debug", action="store_true", default=False if top else argparse.SUPPRESS,
                        help=f"show the traceback of an error (also: {DEBUG_ENV}=1)")
    for action in parser._actions:  # argparse has no public accessor for subparsers
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                _add_debug_flag(child, top=False)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dort",
        description="DORT: recurrent refinement of dynamic objects for multi-camera 3D detection and tracking.")
    parser.add_argument("--version", action="version", version=f"dort-plugin {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        module.add_parser(sub)
    _add_debug_flag(parser, top=True)
    return parser


def error_message(err: BaseException) -> str:
    """The message of an error as the user sees it (no traceback).

    The project's errors (``ValueError``, ``OSError``, ``KeyError``, ``RuntimeError`` subclasses)
    name what is wrong and speak for themselves; any other type is unexpected, and its name helps
    a bug report.
    """
    if isinstance(err, KeyError) and len(err.args) == 1 and isinstance(err.args[0], str):
        text = err.args[0]  # str() of a KeyError would quote the sentence
    else:
        text = str(err)
    text = text.strip() or type(err).__name__
    if not isinstance(err, _EXPECTED):
        text = f"{type(err).__name__}: {text}"
    return text


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    debug = args.debug or os.environ.get(DEBUG_ENV, "") not in ("", "0")
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        if debug:
            raise
        print(f"\ndort {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as err:  # the top-level handler: one line, a non-zero exit
        if debug:
            raise
        print(f"dort {args.command}: error: {error_message(err)}", file=sys.stderr)
        if not isinstance(err, _EXPECTED):
            print(f"(an unexpected error: run with --debug or {DEBUG_ENV}=1 for the traceback)", file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())
