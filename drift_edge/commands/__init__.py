"""One module per ``drift-edge`` subcommand, discovered by ``drift_edge.cli``."""
ORDER = ["run", "models", "train", "evaluate", "export", "bench", "profile", "check", "reference", "report",
         "robustness", "explain", "ratios", "paper"]
