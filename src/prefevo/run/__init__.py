"""What runs trials: a trial and its state, the lockstep and the worker processes, the
experiment grid and its driver, the calibration, and the robustness instrument.

:mod:`~prefevo.run.trial` is one trial (ask, simulate, tell; checkpoints), with
:mod:`~prefevo.run.trial_state` and :mod:`~prefevo.run.trial_result`;
:mod:`~prefevo.run.lockstep` steps many trials through one batch of simulations;
:mod:`~prefevo.run.workers` runs chunks of them in worker processes for
:mod:`~prefevo.run.driver`, which runs an :mod:`~prefevo.run.experiment` into a store;
:mod:`~prefevo.run.calibrate` measures a world's premise on it;
:mod:`~prefevo.run.robustness` measures whether a walk belongs to its controller;
:mod:`~prefevo.run.checkpoints` reads checkpoints pickled by any version;
:mod:`~prefevo.run.offload` is where a trial's simulations and fits run (its caller's
thread, or worker processes a server shares among its trials).
"""
