"""One module per ``drift-edge-deploy`` subcommand, discovered by ``drift_edge.cli`` as
``drift_edge/commands/`` is (``NAME``, ``HELP``, ``DESCRIPTION``, ``add_arguments``, ``run``).

Every module here ships in the slim ``drift-edge-runtime`` wheel (deploy/pyproject.toml), so it
imports only modules that wheel ships: never ``drift_edge.commands`` (its ``_common`` imports the
model code, hence torch); shared argument helpers are ``_args``. tests/test_deploy_install.py
checks that closure."""
ORDER = ["host", "predict", "crosscheck"]
