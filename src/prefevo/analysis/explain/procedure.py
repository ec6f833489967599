"""What did a trained user model learn? Section 4.1's procedure on a stored trial.

The paper takes the user model of a successful FS-PPL trial and 200 policies drawn
at random from the trial's later generations, re-runs each policy, records the six
sensor values at T/2 and the model's output o, and gives the 200 tuples
``(s1, ..., s6, o)`` to symbolic regression with only + - * / allowed; the Pareto
front of error against size (Fig. 4b, Table 1) then says which sensor combinations
the model rewards. :func:`explain_trial` does all of it on a stored trial; the
regression itself is :mod:`prefevo.analysis.explain.regression`, the tables, CSVs and
figures :mod:`prefevo.analysis.explain.output`.

Sensor names (ours, in ``prefevo.robot.parameters.PHOTO_BODIES`` order; the paper labels
its legs differently): s1 torso, s2 front_left, s3 front_right, s4 back_right,
s5 back_left photosensors, s6 compass, all at T/2. A PPL model also sees the six at
T, named s7..s12 in the same order.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from prefevo.analysis.explain.population import resimulate
from prefevo.analysis.explain.regression import (
    DEFAULT_REGRESSION,
    ProgressPoint,
    Regression,
    RegressionConfig,
    symbolic_regression,
)
from prefevo.analysis.explain.stored import StoredTrial, read_trial
from prefevo.run import checkpoints
from prefevo.store import Store, StoreError
from prefevo.users.model import features
from prefevo.variants import trial_variant

HALF_NAMES = ("s1", "s2", "s3", "s4", "s5", "s6")
"""FS-PPL's inputs at T/2: torso, front_left, front_right, back_right, back_left, compass."""
HALF_AND_END_NAMES = HALF_NAMES + ("s7", "s8", "s9", "s10", "s11", "s12")
"""PPL's inputs: s1..s6 at T/2, then the same six sensors at T as s7..s12."""
SENSOR_MEANINGS = {
    "s1": "torso photosensor",
    "s2": "front-left leg photosensor",
    "s3": "front-right leg photosensor",
    "s4": "back-right leg photosensor",
    "s5": "back-left leg photosensor",
    "s6": "compass",
}


@dataclass
class Explanation:
    """Symbolic regression of one trial's user model (section 4.1)."""

    trial_id: int
    variant: str
    user_model: str | None
    generation_range: tuple[int, int]
    """Oldest and newest generation of the populations the policies came from."""
    policies: int
    inputs: np.ndarray
    """``(policies, 6)`` (FS-PPL) or ``(policies, 12)`` (PPL): the model's inputs."""
    outputs: np.ndarray
    """``(policies,)``: the model's output o for each policy."""
    regression: Regression
    notes: list[str] = field(default_factory=list)

    @property
    def names(self) -> tuple[str, ...]:
        return self.regression.names


def sample_policies(
    trial: StoredTrial, count: int, rng: np.random.Generator
) -> tuple[np.ndarray, tuple[int, int]]:
    """``count`` distinct policies drawn at random from the trial's later generations.

    Section 4.1 draws "200 control policies at random from later generations". The
    pool is every distinct genome (by id) of the population snapshots from the
    second half of the trial and of its final population; when that holds fewer
    than ``count``, earlier snapshots are added, newest first, until it is large
    enough (or the trial has no more). Returns ``(genomes (k, 40), (oldest, newest
    generation used))`` with ``k = min(count, pool size)``. StoreError for a trial
    that has not finished.
    """
    result = trial.require_result()
    last = trial.row.generations_done
    sources = [(last, result.genomes, result.ids)]
    for snapshot in reversed(trial.snapshots):
        sources.append((snapshot.generation, snapshot.genomes, snapshot.ids))
    pool: dict[int, np.ndarray] = {}
    oldest = last
    for generation, genomes, ids in sources:
        if generation < last / 2 and len(pool) >= count:
            break
        oldest = min(oldest, generation)
        for genome, genome_id in zip(genomes, ids, strict=True):
            pool.setdefault(int(genome_id), genome)
    keys = sorted(pool)
    chosen = rng.choice(len(keys), size=min(count, len(keys)), replace=False)
    return np.array([pool[keys[i]] for i in sorted(chosen)]), (oldest, last)


def load_user_model(store: Store, trial_id: int) -> Any:
    """The trained UserModel of a finished PPL or FS-PPL trial; StoreError otherwise."""
    return trained_user_model(read_trial(store, trial_id))


def trained_user_model(trial: StoredTrial) -> Any:
    """:func:`load_user_model` of a trial already read."""
    row = trial.row
    if row.variant == "fs":
        raise StoreError(
            f"trial {trial.id} is an fs trial: it has no user model to explain "
            "(choose a ppl or fs-ppl trial)"
        )
    if row.user_model == "oracle":
        raise StoreError(
            f"trial {trial.id} uses the oracle user model: it learned nothing to explain "
            "(choose a trial of a learned user model)"
        )
    if row.status != "done":
        raise StoreError(f"trial {trial.id} is {row.status}, not finished")
    blob = trial.require_result().user_model_pickle
    store = trial.store
    if blob is None and store.compact_of is not None:
        raise StoreError(
            f"{str(store.path)!r} is a compact store (made from {store.compact_of}): it "
            "keeps no user models; explain needs the full store (docs/replication.md "
            "says how to regenerate it)"
        )
    if blob is None:
        raise StoreError(f"trial {trial.id} has no stored user model")
    return checkpoints.loads(blob)  # a model pickled before a module moved, too


def explain_trial(
    store: Store,
    trial_id: int,
    policies: int = 200,
    config: RegressionConfig = DEFAULT_REGRESSION,
    *,
    threads: int | None = None,
    on_progress: Callable[[ProgressPoint], None] | None = None,
) -> Explanation:
    """Section 4.1 on a stored trial: sample, re-run, read the model, regress.

    ``policies`` are drawn with ``config.seed`` (:func:`sample_policies`), re-run on
    the trial's task and robot, and their model inputs (:data:`HALF_NAMES` for FS-PPL,
    :data:`HALF_AND_END_NAMES` for PPL) fed to the trial's user model; the model's
    raw output o (before FS-PPL clips it to [0, 1]) is the regression's target.
    Raises StoreError for an unknown, unfinished or FS trial.
    """
    if not isinstance(policies, int) or policies < 2:
        raise ValueError(f"policies must be an integer >= 2, got {policies!r}")
    trial = read_trial(store, trial_id)
    model = trained_user_model(trial)
    inputs_kind = trial_variant(trial.row.variant, trial.config.fs_ppl_prefers).model_inputs
    assert inputs_kind is not None
    rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(trial_id,)))
    genomes, generations = sample_policies(trial, policies, rng)
    behaviors = resimulate(trial.config, genomes, threads=threads)
    # the inputs the model was trained on: the sensors at T/2 (section 4.1), for PPL also at T
    x = features(behaviors, inputs_kind, trial.config.user_model)
    o = np.asarray(model.predict(x), dtype=np.float64)
    names = HALF_NAMES if inputs_kind == "half" else HALF_AND_END_NAMES
    notes = []
    if len(genomes) < policies:
        notes.append(
            f"the trial holds only {len(genomes)} distinct policies in its snapshots; "
            f"all of them were used instead of {policies}"
        )
    if trial.config.user_model == "no-compass":
        notes.append("no-compass model: its compass inputs are the constant 1 (section 3)")
    try:
        regression = symbolic_regression(x, o, names, config, on_progress=on_progress)
    except ValueError as error:
        raise StoreError(f"trial {trial_id}: {error}") from None
    return Explanation(
        trial_id=trial_id,
        variant=trial.row.variant,
        user_model=trial.row.user_model,
        generation_range=generations,
        policies=len(genomes),
        inputs=x,
        outputs=o,
        regression=regression,
        notes=notes,
    )
