"""Design-space exploration: search space, Optuna study, trials, reports."""
