"""Design-space exploration: search space, Optuna study, trials, reports.

``space`` (the YAML schema), ``datasets`` (the faces a trial trains and validates on),
``objectives`` (one trial: train -> quantize -> emulate -> estimate), ``trial`` (the Optuna
objective and what it records), ``study`` (storage, samplers, worker processes, heartbeats),
``worker`` (the worker process), ``report`` (results folder, Pareto set, plots), ``run`` (the
whole ``hwcodesign explore``), ``export`` (``export --from-study``), ``cli`` (arguments).
Nothing here is imported by ``hwcodesign --help``; optuna and torch load when a command runs.
It sits above :mod:`hwcodesign.dsm`: a study may optimise the driver-state figures of a model
(blink F1 and the others of :mod:`hwcodesign.dsm.split`).
"""
