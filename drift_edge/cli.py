"""``drift-edge`` console script: thin argument parsing; every subcommand lives in
``drift_edge/commands/<name>.py`` with ``NAME``, ``HELP``, ``add_arguments`` and ``run``.

The same :func:`main` runs ``drift-edge-deploy`` (:mod:`drift_edge.deploy_cli`, the slim
``drift-edge-runtime`` distribution), whose subcommands live in ``drift_edge/deploy_commands/``:
one parser, one error path and one exit-code contract for both programs. Nothing here imports a
subcommand package but the one it is given, so the deploy program never imports ``commands``."""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import traceback

from . import __version__
from .errors import EXIT_INTERRUPTED, BadInput, CheckFailed, InternalError, is_path_error, path_error_message


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # usage errors: exit 2 with one line saying what and where to look
        self.exit(BadInput.exit_code, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


#: the full toolkit's program: its name, its subcommand package, its ``--help`` text
PROG = "drift-edge"
COMMANDS = "drift_edge.commands"
DESCRIPTION = ("Take the DRIFT paper's four multispectral terrain classifiers from PyTorch to an edge "
               "CPU: export, quantise, benchmark, check and report.")


def _commands(package: str = COMMANDS):
    """The subcommand modules of ``package`` (a dotted name), in its ``ORDER``; names starting
    with ``_`` are helpers, not subcommands."""
    commands = importlib.import_module(package)
    mods = []
    for info in pkgutil.iter_modules(commands.__path__):
        if info.name.startswith("_"):
            continue
        mods.append(importlib.import_module(f"{commands.__name__}.{info.name}"))
    order = getattr(commands, "ORDER", [])
    mods.sort(key=lambda m: (order.index(m.NAME) if m.NAME in order else len(order), m.NAME))
    return mods


def build_parser(*, prog: str = PROG, commands: str = COMMANDS,
                 description: str = DESCRIPTION) -> argparse.ArgumentParser:
    parser = _Parser(prog=prog, description=description)
    parser.add_argument("--version", action="version", version=f"{prog} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for mod in _commands(commands):
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP))
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def _one_line(e: BaseException) -> str:
    from .mdtable import printable
    text = str(e).strip()
    return printable(text.splitlines()[0]) if text else type(e).__name__


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that every ``with`` block and ``subprocess.run``
    unwinds: a bench's worker is killed with it, and staging folders are removed. A
    BaseException, like KeyboardInterrupt: no per-variant ``except Exception`` records it."""


def _on_sigterm(signum, frame):
    raise Terminated()


def main(argv=None, *, prog: str = PROG, commands: str = COMMANDS, description: str = DESCRIPTION) -> int:
    """Run one subcommand; returns its exit code (see :mod:`drift_edge.errors`): 0 success,
    1 a check failed, 2 bad input or usage (one line on stderr), 3 an internal error (a bug:
    traceback and a line asking to report it), 130 interrupted. ``prog``, ``commands`` (the
    package of subcommand modules) and ``description`` name the program: ``drift-edge`` by
    default, ``drift-edge-deploy`` from :mod:`drift_edge.deploy_cli`."""
    from .telemetry import disable_telemetry
    disable_telemetry()   # before anything imports onnxruntime, openvino or nncf: nothing is ever sent
    from . import catalog
    try:
        catalog.load_plugins()   # backend plugins first: every list of runtimes below includes them
    except BadInput as e:
        print(f"{prog}: error: {_one_line(e)}", file=sys.stderr)
        return BadInput.exit_code
    parser = build_parser(prog=prog, commands=commands, description=description)
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:               # --help, --version (0) and usage errors (2): a code, like the rest
        return e.code if isinstance(e.code, int) else (0 if e.code is None else BadInput.exit_code)
    cmd = f"{prog} {args.command}"
    import signal
    import threading
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return int(args._run(args) or 0)
    except Terminated:
        print(f"{cmd}: terminated (SIGTERM); its worker processes were stopped and nothing half-written "
              "was kept", file=sys.stderr)
        return 128 + signal.SIGTERM
    except CheckFailed as e:
        print(f"{cmd}: FAILED: {_printable(e)}", file=sys.stderr)
        return CheckFailed.exit_code
    except BadInput as e:
        print(f"{cmd}: error: {_one_line(e)}", file=sys.stderr)
        return BadInput.exit_code
    except OSError as e:
        if not is_path_error(e):
            return _internal(cmd, e, prog)
        print(f"{cmd}: error: {_printable(path_error_message(e))}", file=sys.stderr)
        return BadInput.exit_code
    except KeyboardInterrupt:
        print(f"{cmd}: interrupted; nothing half-written was kept", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as e:  # noqa: BLE001 - everything else is a bug, never a failed check
        return _internal(cmd, e, prog)


def _printable(e) -> str:
    from .mdtable import printable
    return printable(str(e))


def _internal(cmd: str, e: BaseException, prog: str = PROG) -> int:
    traceback.print_exception(type(e), e, e.__traceback__, file=sys.stderr)
    print(f"{cmd}: internal error ({type(e).__name__}: {_one_line(e)}). This is a bug in drift-edge, not a "
          f"problem with your input; please report it with the traceback above ({prog} {__version__}).",
          file=sys.stderr)
    return InternalError.exit_code


if __name__ == "__main__":
    sys.exit(main())
