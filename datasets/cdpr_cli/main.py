"""The ``cdpr`` entry point: builds the argument parser from the command-group modules.

Each group module exposes ``register(commands, bench)``: ``commands`` is the top-level
sub-parser collection, ``bench`` the one under ``cdpr bench``. A command's handler is stored
as ``func`` and returns the process exit status.

Every command shows its flags' defaults in ``--help`` and takes ``--json`` (the result, and
any error, as one JSON object on stdout) and ``--quiet`` (nothing on stderr but errors: no
progress bars, no log lines, no warnings); commands that run workers take ``--jobs``
(default :data:`DEFAULT_JOBS`).

Exit status (:data:`EXIT_CODES`): 0 success; 1 the computation failed; 2 bad input (a missing
or invalid file, flag or value, a set that cannot be used); 3 the result was computed but is
not trustworthy (e.g. a calibration that fails its trust checks: ``rig.yaml`` not written);
130 interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import os
import sys
from collections.abc import Iterator, Sequence
from typing import Any

GROUP_MODULES = (
    "cdpr_cli.servo_cmds",
    "cdpr_cli.dataset_cmds",
    "cdpr_cli.calib_cmds",
    "cdpr_cli.perception_cmds",
    "cdpr_cli.refine_cmds",
    "cdpr_cli.demo_cmd",
    "cdpr_cli.plan_cmd",
    "cdpr_cli.sweep_cmd",
)


EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_UNTRUSTWORTHY = 3
EXIT_INTERRUPTED = 130
EXIT_CODES = {
    EXIT_OK: "success",
    EXIT_FAILED: "the computation failed",
    EXIT_BAD_INPUT: "bad input: a missing or invalid file, flag or value, or an unusable set",
    EXIT_UNTRUSTWORTHY: "the result was computed but is not trustworthy (not written)",
    EXIT_INTERRUPTED: "interrupted",
}

DEFAULT_JOBS = 2
"""Worker processes of every command that has ``--jobs``."""


class CliError(Exception):
    """A user-facing error: printed as one line on stderr, exit status 2 (bad input)."""

    exit_status = EXIT_BAD_INPUT


class ComputationError(CliError):
    """The inputs were valid but the computation failed: exit status 1."""

    exit_status = EXIT_FAILED


class UntrustworthyError(CliError):
    """A result was computed but fails its trust checks (and was not written): exit status 3."""

    exit_status = EXIT_UNTRUSTWORTHY


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Defaults shown after each flag's help; descriptions and epilogs kept as written.

    A default that says nothing (``None``, an off switch, a required argument) is not shown;
    ``ArgumentDefaultsHelpFormatter`` already skips ``SUPPRESS``.
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False or action.required:
            return action.help
        return super()._get_help_string(action)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def add_jobs_option(p: argparse.ArgumentParser, help: str = "worker processes") -> None:
    """``--jobs N`` (N >= 1, default :data:`DEFAULT_JOBS`) on a command that runs workers."""
    p.add_argument("--jobs", type=_positive_int, default=DEFAULT_JOBS, help=help)


def _options(p: argparse.ArgumentParser) -> set[str]:
    return {o for a in p._actions for o in a.option_strings}


def _subparsers(p: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    return [sp for a in p._actions if isinstance(a, argparse._SubParsersAction)
            for sp in a.choices.values()]  # fmt: skip


def leaf_parsers(p: argparse.ArgumentParser) -> Iterator[argparse.ArgumentParser]:
    """Every command parser below ``p`` that runs something (has no sub-commands)."""
    subs = _subparsers(p)
    if not subs:
        yield p
    for sp in subs:
        yield from leaf_parsers(sp)


def _conform(p: argparse.ArgumentParser) -> None:
    """The options every command has: defaults shown, ``--json`` and ``--quiet``."""
    p.formatter_class = HelpFormatter
    for sp in _subparsers(p):
        _conform(sp)
    if not _subparsers(p) and p.prog != "cdpr":
        opts = _options(p)
        if "--json" not in opts:
            p.add_argument("--json", action="store_true",
                           help="print the result (or the error) as one JSON object")  # fmt: skip
        if "--quiet" not in opts:
            p.add_argument("--quiet", action="store_true",
                           help="print nothing on stderr but errors")  # fmt: skip


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("cdpr-vision")
    except PackageNotFoundError:
        return "unknown (not installed)"


class _VersionAction(argparse.Action):
    """``--version``: the installed version, looked up only when asked (startup stays fast)."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS,
                 default: Any = argparse.SUPPRESS, help: str | None = None) -> None:  # fmt: skip
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:  # fmt: skip
        print(f"cdpr {_version()}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    """Return the full ``cdpr`` parser."""
    parser = argparse.ArgumentParser(
        prog="cdpr",
        description="Calibrate, perceive and servo a large cable-driven parallel robot.",
        epilog="exit status:\n" + "\n".join(f"  {k:3d}  {v}" for k, v in EXIT_CODES.items()),
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action=_VersionAction, help="print the version and exit")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    bench_parser = commands.add_parser("bench", help="benchmarks printing one JSON object")
    bench = bench_parser.add_subparsers(dest="bench", required=True, metavar="WHAT")
    for name in GROUP_MODULES:
        importlib.import_module(name).register(commands, bench)
    _conform(parser)
    return parser


@contextlib.contextmanager
def _stderr_silenced(enabled: bool) -> Iterator[None]:
    """Drop what Python writes to stderr (progress bars, logs, warnings) while enabled."""
    if not enabled:
        yield
        return
    with open(os.devnull, "w") as null, contextlib.redirect_stderr(null):
        yield


def _report_error(args: Any, message: str, status: int) -> int:
    print(f"cdpr: error: {message}", file=sys.stderr)
    if getattr(args, "json", False):
        print(json.dumps({"error": message, "exit_status": status,
                          "meaning": EXIT_CODES.get(status, "")}))  # fmt: skip
    return status


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``cdpr``; return the exit status (see the module docstring)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with _stderr_silenced(bool(getattr(args, "quiet", False))):
            status = int(args.func(args))
    except CliError as exc:
        return _report_error(args, str(exc), exc.exit_status)
    except KeyboardInterrupt:
        return _report_error(args, "interrupted", EXIT_INTERRUPTED)
    except Exception as exc:
        if not getattr(args, "json", False):
            raise  # a bug: the traceback is what a developer needs
        return _report_error(args, f"{type(exc).__name__}: {exc}", EXIT_FAILED)
    return status


if __name__ == "__main__":
    sys.exit(main())
