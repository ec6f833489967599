"""``prefevo calibrate``: does a world hold the paper's premise, and at what budget?

The paper's account (section 3) rests on a premise about the world: fitness alone
(FS) is deceived by the barrier, while a user who rewards reaching the barrier's
edge at T/2 steers FS-PPL round it to the light. Whether a world holds it, and at
what budget, is measured here with the instrument that bounds learning, the oracle
user model (prefevo.users.oracle), over many seeds, on the experiment machinery
(parallel, resumable, stored):

* FS and oracle FS-PPL (and, with ``learned``, FS-PPL with the paper's 6-3-1
  model): the share of trials whose best dEnd is within ``reached_below`` of the
  light, and the median best dEnd, at each budget. One experiment runs to the
  largest budget; a trial's generation ``b`` is what a budget of ``b`` gives
  (a trial's course does not depend on its budget). With ``bound``, PPL with the
  oracle too: eq. 5 known exactly guides the search, the ceiling of what guidance
  can give in this world at this budget.
* learnability: can the user model's T/2 sensors tell dEdge? Policies of the kind
  the loop shows (the oracle FS-PPL trials' populations, up to the smallest budget)
  are simulated once; the paper's 6-3-1 model, the linear one and the one without
  compass are trained on ``m`` of them (m = 16, 32, 64) with eq. 4's scores of a
  full tournament under eq. 8, and scored by the Spearman rank correlation of
  their predictions with -dEdge on the others (premise of Fig. 3b and 3c: the
  6-3-1 model with the compass learns markedly better).
* the shipped reference (round the barrier) and barrier (fitness-only) controllers'
  fitness in this world.

This module runs the trials and measures what needs a simulation or a fit
(learnability, the controllers); the table, which reads the held-out outcomes and
tests them as the report does, is :mod:`prefevo.analysis.report.calibration`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Literal

import numpy as np
from scipy.stats import spearmanr

from prefevo.robot.evaluate import Behaviors, evaluate
from prefevo.robot.reference import barrier_genome, reference_genome
from prefevo.run.driver import Progress, run_experiment
from prefevo.run.experiment import ExperimentConfig, experiment_from_dict
from prefevo.store import Store, StoreError
from prefevo.users.model import UserModelConfig, features
from prefevo.users.preferences import pairs_for_new_policy, scores
from prefevo.users.registry import learned_model
from prefevo.world import World

LEARNABILITY_SHOWN = (16, 32, 64)
"""Shown policies the learnability check trains on (a trial shows one per round)."""
LEARNABILITY_CONDITIONS = ("mlp", "linear", "no-compass", "gp", "ensemble")
FIXED_SIZE = ("linear", "gp", "ensemble")
"""The learned models whose size the ``hidden`` setting does not change."""


@dataclass(frozen=True)
class CalibrationPlan:
    """What a calibration runs."""

    world: World
    seeds: int = 10
    budgets: tuple[int, ...] = (150, 300)
    seed: int = 2026
    """The experiment seed (a calibration's trials are not the replication's)."""
    learned: bool = False
    """Also run FS-PPL with the paper's learned 6-3-1 model (``NAME-learned``)."""
    bound: bool = False
    """Also run PPL with the oracle: the search guided by eq. 5 known exactly (edge at
    T/2 and light at T, no fitness), the most a user's guidance can give in this world
    and budget. Where even it does not reach the light, the world is too hard to
    search at the budget, whatever the quality; where it does and oracle FS-PPL does
    not, FS-PPL's quality (eq. 1 times the score) is what fails."""
    reached_below: float = 1.0
    trial: dict[str, Any] = field(default_factory=dict)
    """Further TrialConfig options for every trial."""
    learnability_policies: int = 400
    learnability_repeats: int = 5
    learnability_iterations: int = 2000

    @property
    def name(self) -> str:
        options = "".join(f"-{key}-{value}" for key, value in sorted(self.trial.items()))
        return f"calibrate-{self.world.name}-s{self.seed}-g{max(self.budgets)}{options}"

    def experiment(self) -> ExperimentConfig:
        """FS and oracle FS-PPL, what every calibration runs."""
        return self._experiment(self.name, ["fs", "fs-ppl"], ["oracle"])

    def experiments(self) -> list[ExperimentConfig]:
        """What the calibration runs: :meth:`experiment`; with ``learned``, FS-PPL with
        the 6-3-1 model as an experiment of its own (``NAME-learned``); with ``bound``,
        oracle PPL likewise (``NAME-bound``). So adding an arm to a calibration already
        run runs only its trials: a trial's seed is its place in the grid
        (prefevo.run.experiment.trial_seed), not its experiment's name."""
        out = [self.experiment()]
        if self.learned:
            out.append(self._experiment(f"{self.name}-learned", ["fs-ppl"], ["mlp"]))
        if self.bound:
            out.append(self._experiment(f"{self.name}-bound", ["ppl"], ["oracle"]))
        return out

    def _experiment(self, name: str, variants: list[str], models: list[str]) -> ExperimentConfig:
        return experiment_from_dict(
            {
                "name": name,
                "seed": self.seed,
                "variants": variants,
                "user_models": models,
                "trials": self.seeds,
                "generations": max(self.budgets),
                "chunk": 25,
                "world": self.world.base or self.world.name,
                "robot": self.world.robot.model_dump(),
                "task": self.world.task.model_dump(),
                "trial": dict(self.trial),
            },
            source=f"calibration of {self.world.name}",
        )


def run_calibration(
    plan: CalibrationPlan,
    store: Store,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    on_progress: Callable[[str, Progress], None] | None = None,
) -> None:
    """Run (or resume) the calibration's trials; the table is measured on them by
    :func:`prefevo.analysis.report.calibration.measure` (the analysis sits above the
    runners: tests/test_packages.py).

    ``on_progress(experiment_name, progress)`` follows each experiment in turn."""
    for experiment in plan.experiments():
        follow = None if on_progress is None else partial(on_progress, experiment.name)
        progress: Progress = run_experiment(
            experiment, store, workers=workers, scheduler=scheduler, on_progress=follow
        )
        if progress.failed:
            raise StoreError(f"{progress.failed} calibration trials failed; see `prefevo report`")


def _loop_policies(plan: CalibrationPlan, store: Store, rows: list[Any]) -> np.ndarray:
    """Distinct genomes of the trials' populations up to the smallest budget."""
    seen: dict[bytes, np.ndarray] = {}
    for row in rows:
        snapshots = store.snapshots(row.id)
        until = max(min(plan.budgets), min(s["generation"] for s in snapshots))
        for snapshot in snapshots:
            if snapshot["generation"] <= until:
                for genome in snapshot["genomes"]:
                    seen.setdefault(genome.tobytes(), genome)
    genomes = np.array(list(seen.values()))
    rng = np.random.default_rng(plan.seed)
    count = min(plan.learnability_policies, len(genomes))
    return genomes[np.sort(rng.choice(len(genomes), count, replace=False))]


def learnability(plan: CalibrationPlan, store: Store, rows: list[Any]) -> dict[str, Any]:
    """Held-out Spearman of each model's predictions with -dEdge (module docstring)."""
    if not rows:
        return {}
    genomes = _loop_policies(plan, store, rows)
    behaviors = evaluate(genomes, plan.world.task, plan.world.robot)
    out: dict[str, Any] = {"policies": len(genomes)}
    for condition in LEARNABILITY_CONDITIONS:
        out[condition] = {
            str(m): held_out_spearman(
                behaviors,
                condition,
                m,
                seed=plan.seed,
                repeats=plan.learnability_repeats,
                iterations=plan.learnability_iterations,
            )
            for m in LEARNABILITY_SHOWN
            if m < len(genomes) - 10
        }
    return out


def held_out_spearman(
    behaviors: Behaviors,
    condition: str,
    shown: int,
    *,
    hidden: int = 3,
    seed: int = 2026,
    repeats: int = 5,
    iterations: int = 2000,
    target: Literal["eq4", "d-edge"] = "eq4",
    comparisons: int | None = None,
    teacher: Callable[[np.ndarray, int], np.ndarray] | None = None,
) -> float:
    """How well a user model learns dEdge from ``shown`` policies of ``behaviors``:
    trained on eq. 4's scores of a full tournament among them under eq. 8, the mean
    over ``repeats`` draws of the Spearman correlation of its predictions with
    -dEdge on the other policies.

    ``comparisons = k`` (``comparisons_per_policy``): each shown policy, in turn, is
    compared with k of those before it only (drawn as a trial draws them,
    :func:`prefevo.users.preferences.pairs_for_new_policy`), and the scores are eq. 4
    generalised to that incomplete matrix: what the model learns from about k answers
    a policy instead of m.

    ``target = "d-edge"`` trains on -dEdge itself, scaled to [0, 1] over the shown
    policies, instead of eq. 4's scores: a what-if with the distances the answers
    cannot give. Eq. 4's scores of a full noiseless tournament are the policies'
    ranks, evenly spaced; any scoring of the same answers (Bradley-Terry's, say)
    can change only the spacing, and this is the spacing of the truth.

    ``teacher(train, repeat)``: the scores another teacher gives the shown policies
    ``train`` (rows of ``behaviors``, in the order shown) in draw ``repeat``, instead of
    the noiseless tournament's (a crowd's, ``scripts/learnability.py --crowd``). The
    draws of policies and the models' initial weights are the same as without it, so
    the two compare draw by draw."""
    if target not in ("eq4", "d-edge"):
        raise ValueError(f"target must be 'eq4' or 'd-edge', got {target!r}")
    if teacher is not None and (target != "eq4" or comparisons is not None):
        raise ValueError("a teacher gives its own scores: no target or comparisons with it")
    x = features(behaviors, "half", condition)  # type: ignore[arg-type]
    d_edge = behaviors.d_edge
    rng = np.random.default_rng([seed, shown, LEARNABILITY_CONDITIONS.index(condition)])
    config = UserModelConfig(condition=condition, hidden=hidden)  # type: ignore[arg-type]
    values = []
    for repeat in range(repeats):
        order = rng.permutation(len(d_edge))
        train, test = order[:shown], order[shown:]
        # eq. 4 on a full tournament under eq. 8: P[i, j] = +1 if i is nearer the edge
        if teacher is not None:
            y = teacher(train, repeat)
        elif target == "eq4":
            tournament = np.sign(d_edge[train][None, :] - d_edge[train][:, None])
            if comparisons is None:
                y = scores(tournament)
            else:
                answered = np.zeros(tournament.shape, dtype=bool)
                for new_row in range(1, shown):
                    for earlier, new in pairs_for_new_policy(new_row, comparisons, rng):
                        answered[earlier, new] = answered[new, earlier] = True
                y = scores(np.where(answered, tournament, 0.0), answered)
        else:
            nearness = -d_edge[train]
            y = (nearness - nearness.min()) / (np.ptp(nearness) or 1.0)  # all equal: all 0
        model = learned_model(config, seed=repeat)
        model.fit_scaling(x)
        model.train(x[train], y, iterations)
        rho = spearmanr(model.predict(x[test]), -d_edge[test]).statistic
        values.append(0.0 if not np.isfinite(rho) else float(rho))
    return float(np.mean(values))


def controller_fitness(world: World) -> dict[str, dict[str, float]]:
    """Eq. 1, dEnd and the highest y of the shipped reference and barrier controllers;
    none in a world whose robot is not the paper's network (a clock's 48 weights)."""
    genomes = [reference_genome(), barrier_genome()]
    if world.robot.n_weights != genomes[0].size:
        return {}
    b = evaluate(np.stack(genomes), world.task, world.robot)
    return {
        label: {
            "fitness": float(b.fitness[i]),
            "d_end": float(b.d_end[i]),
            "max_y": float(b.max_y[i]),
        }
        for i, label in enumerate(("reference", "barrier"))
    }
