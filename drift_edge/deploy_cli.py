"""``drift-edge-deploy`` console script, the program of the slim ``drift-edge-runtime``
distribution (deploy/, docs/deploy.md): what a robot runs with numpy and ONNX Runtime only.

It is :func:`drift_edge.cli.main` with another name and another subcommand package
(``drift_edge/deploy_commands/``), so its exit codes are ``drift-edge``'s: 0 ok, 1 a check failed,
2 bad input (one line), 3 an internal error (with its traceback), 130 interrupted."""
from __future__ import annotations

import sys

from . import cli

PROG = "drift-edge-deploy"
COMMANDS = "drift_edge.deploy_commands"
DESCRIPTION = ("Run a verified drift-edge export on this CPU with ONNX Runtime alone (no torch): name the host, "
               "classify raw-band arrays. Exporting, int8 builds and benchmarks are the full drift-edge's.")


def main(argv=None) -> int:
    return cli.main(argv, prog=PROG, commands=COMMANDS, description=DESCRIPTION)


if __name__ == "__main__":
    sys.exit(main())
