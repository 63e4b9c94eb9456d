"""The CLI as the tests call it: ``drift_edge.cli.main`` on string arguments, its exit code returned
(argparse's ``SystemExit`` included)."""
from drift_edge.cli import main


def run(*argv) -> int:
    try:
        return main([str(a) for a in argv])
    except SystemExit as e:
        return e.code
