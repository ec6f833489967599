"""Can the user model's inputs tell where the robot is? A check with plenty of data.

Re-simulates the policies stored in an experiment's population snapshots, then
fits the user-model architecture (6 inputs at T/2, 3 logistic hidden units, as
FS-PPL's; or without hidden layer, or without the compass) to dEdge (eq. 6, the
FS-PPL surrogate's criterion) on two thirds of them and reports the Spearman rank
correlation on the other third. High held-out correlation with many examples means
the sensors do encode the robot's place at T/2 and a failing trial lacked
preferences; low means the inputs themselves alias the places.

``--oracle-noise S ...`` gives, for comparison, the rank correlation with -dEdge of
the noisy oracle's criterion (``oracle_noise = S``; dEdge plus its per-policy
error) over the same policies, mean of 5 keys: the accuracy of that oracle on the
scale of the models' held-out Spearman.

``--shown M ...`` measures instead what the loop can give: each model trained on eq.
4's scores of a full tournament among M of the policies (as ``prefevo calibrate``'s
learnability, :func:`prefevo.run.calibrate.held_out_spearman`), scored on the others.
With ``--target d-edge`` the models are trained on the M policies' -dEdge instead:
what any rescaling of eq. 4's scores (Bradley-Terry's) could give at most. With
``--comparisons K`` each shown policy meets K earlier ones only, as a trial with
``comparisons_per_policy = K`` asks: about K answers a policy instead of M.

``--crowd FILE.toml`` (or ``--crowd b-pref``, B-Pref's teachers) puts beside each
``--shown`` row the same models trained on the tournament as a crowd of surrogates
answers it (``[trial] crowd``, docs/crowds.md): the crowd's own code
(:mod:`prefevo.users.crowd`) answers every pair and P adds the answers up (eq. 4
generalised), on the same draws of policies and initial weights. Every member
answers each pair, or the quickest K with ``--crowd-answers K`` (the crowd's
``crowd_answers``). A member's rule, where it names none, is eq. 8, the criterion
the models are scored against.

``--pool final`` draws the policies from the trials' final populations instead of
their population snapshots: what a compact store keeps.

The robots are simulated in their trials' own world (robot and task). With
``--photosensors directional`` the same robots, in the same poses at T/2, are
read by hypothetical directional photosensors instead of the task's isotropic ones
(a what-if computed from the recorded poses; the robots' motion is unchanged):
each sensor faces outward (the torso's forward, each leg from the torso's centre
through its hip) and reads the isotropic value times ``(1 + cos a) / 2``, ``a`` the
angle between its facing and the light. Such sensors report the light's bearing
relative to the body strongly, so that with the compass a model could tell the
robot's place.

    python scripts/learnability.py results/paper.db --experiment paper-g150
    python scripts/learnability.py results/paper.db --experiment paper-g150 \
        --photosensors directional --hidden 3 16
    python scripts/learnability.py calibration.db --experiment NAME --shown 32 64 128 \
        --hidden 3 16
    python scripts/learnability.py results/replication.db --experiment replication-v2 \
        --pool final --shown 32 64 128 --crowd b-pref [--crowd-answers 1]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

import numpy as np
from pydantic import ValidationError
from scipy.stats import spearmanr

from prefevo.cli.argtypes import positive_int
from prefevo.config import TrialConfig, stored_trial_config
from prefevo.errors import ConfigError, format_validation_error, read_toml
from prefevo.robot import sensors
from prefevo.robot.evaluate import Behaviors, evaluate
from prefevo.robot.parameters import RobotParameters
from prefevo.run.calibrate import FIXED_SIZE, LEARNABILITY_CONDITIONS, held_out_spearman
from prefevo.run.trial_setup import make_crowd
from prefevo.run.trial_state import PopulationBehaviors
from prefevo.store import Store
from prefevo.task import Task
from prefevo.users.base import ShownPolicy
from prefevo.users.crowd import SurrogateCrowd
from prefevo.users.model import UserModelConfig, features
from prefevo.users.oracle import policy_noise
from prefevo.users.preferences import PreferenceMatrix, pairs_for_new_policy
from prefevo.users.registry import learned_model
from prefevo.variants import trial_variant

CROWD_PRESETS = {
    # B-Pref's teachers (Lee et al. 2021) as docs/crowds.md maps them: two plain
    # members, its mistaken teacher (noise), its myopic one and its skipping one. Its
    # myopic teacher weighs a segment's end most; the models here are scored against
    # eq. 8 (dEdge at T/2), so the myopic member judges by eq. 5, which weighs where
    # the robot ends at T as much. Equal latencies: with --crowd-answers K the K
    # members who answer are drawn for each pair.
    "b-pref": {
        "crowd": [{}, {}, {"noise": 0.2}, {"rule": "edge_and_end"}, {"skip": 0.3}],
    },
}

EVERY_MEMBER_DONE = 2**62
"""Training iterations to poll a crowd's pair with: no model trains between the
answers here, so the pair closes at once, the members' latencies ordering them."""


class OneLineParser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def crowd_config(source: str, answers: int | None) -> TrialConfig:
    """The crowd of ``source`` (a preset's name, or a TOML file of ``crowd`` and
    ``crowd_answers``, at its top or in its ``[trial]``), validated as a trial's;
    ``answers`` overrides its ``crowd_answers``. FS-PPL's config, so that a member
    naming no rule judges by eq. 8."""
    table: dict[str, Any]
    if source in CROWD_PRESETS:
        table = dict(CROWD_PRESETS[source])
    else:
        data = read_toml(source, "crowd")
        found = data.get("trial", data)
        others = sorted(set(found) - {"crowd", "crowd_answers"}) if isinstance(found, dict) else []
        if not isinstance(found, dict) or "crowd" not in found or others:
            problem = (
                f"only crowd and crowd_answers are read, not {others[0]!r}"
                if others
                else ("no crowd = [...] in it")
            )
            raise ConfigError([f"crowd file {source!r}: {problem}"])
        table = dict(found)
    if answers is not None:
        table["crowd_answers"] = answers
    try:
        return TrialConfig.model_validate({"variant": "fs-ppl", **table})
    except ValidationError as error:
        raise ConfigError(format_validation_error(error, f"crowd {source!r}")) from None


def describe_crowd(config: TrialConfig) -> str:
    rules = {"edge": "eq. 8", "edge_and_end": "eq. 5", None: "eq. 8"}
    members = []
    for member in config.crowd:
        traits = [f"{name} {getattr(member, name):g}" for name in ("noise", "skip")]
        members.append(" ".join([rules[member.rule], *(t for t in traits if not t.endswith(" 0"))]))
    closes = (
        f"the quickest {config.crowd_answers} answer each pair"
        if config.crowd_answers
        else "every member answers each pair"
    )
    return f"{len(config.crowd)} members ({'; '.join(members)}), {closes}"


def crowd_tournament(crowd: SurrogateCrowd, shown: Sequence[ShownPolicy]) -> PreferenceMatrix:
    """P of a full tournament among ``shown`` as ``crowd`` answers it: each policy in
    turn against every one shown before it, as a trial asks (section 2.2.1), and
    every answer that closed a pair added to P with its member (docs/crowds.md)."""
    matrix = PreferenceMatrix()
    for row, policy in enumerate(shown):
        matrix.add(policy.key)
        for earlier, new in pairs_for_new_policy(row):
            pending = crowd.request(shown[earlier], shown[new])
            while (answers := pending.poll(EVERY_MEMBER_DONE)) is None:
                pass  # a fatigued member's latency can pass one poll's iterations
            for given in answers:
                matrix.record(earlier, new, given.answer, member=given.member)
    return matrix


def crowd_teacher(
    config: TrialConfig,
    behaviors: Behaviors,
    genomes: np.ndarray,
    seed: int,
    taught: list[tuple[int, float, float]],
) -> Callable[[np.ndarray, int], np.ndarray]:
    """The crowd's eq. 4 scores of the shown policies, for held_out_spearman's
    ``teacher``; each tournament's (shown, answers a pair, Spearman of the scores with
    -dEdge) is appended to ``taught``. A draw's crowd comes from (seed, shown, draw)."""
    variant = trial_variant(config.variant, config.fs_ppl_prefers)
    population = PopulationBehaviors.empty(len(behaviors))
    population.update(np.arange(len(behaviors)), behaviors)

    def teach(train: np.ndarray, repeat: int) -> np.ndarray:
        user_seed = np.random.SeedSequence([seed, len(train), repeat])
        crowd = make_crowd(config, variant, user_seed)
        shown = [population.policy(int(i), int(i), genomes[i]) for i in train]
        matrix = crowd_tournament(crowd, shown)
        y = matrix.scores()
        pairs = len(train) * (len(train) - 1) // 2
        rho = spearmanr(y, -behaviors.d_edge[train]).statistic
        taught.append((len(train), len(matrix.history) / pairs, float(rho)))
        return y

    return teach


def directional_photo(poses: np.ndarray, task: Task) -> np.ndarray:
    """Directional photosensor values of robots in ``poses`` ``(n, 5, 7)`` (torso then
    legs: position, quaternion w x y z), ``(n, 5)``."""
    xy = poses[:, :, :2]
    isotropic = sensors.photo(xy, task.target, task.light_falloff)
    w, qx, qy, qz = (poses[:, 0, k] for k in range(3, 7))
    # the torso's local +y axis in the world (second column of its rotation matrix)
    forward = np.column_stack([2 * (qx * qy - w * qz), 1 - 2 * (qx * qx + qz * qz)])
    facing = np.concatenate([forward[:, None, :], xy[:, 1:] - xy[:, :1]], axis=1)
    to_light = np.asarray(task.target) - xy
    cos = (facing * to_light).sum(axis=2) / (
        np.linalg.norm(facing, axis=2) * np.linalg.norm(to_light, axis=2) + 1e-12
    )
    return isotropic * (1.0 + cos) / 2.0


def reread(behaviors: Behaviors, task: Task) -> Behaviors:
    """``behaviors`` with the photosensors at T/2 read as directional ones."""
    assert behaviors.poses is not None and behaviors.pose_every == task.half_step
    photo = directional_photo(behaviors.poses[:, 1], task)
    return dataclasses.replace(
        behaviors, sensors_half=np.column_stack([photo, behaviors.sensors_half[:, -1]])
    )


def read_pool(
    database: str, experiment: str, pool: str
) -> tuple[np.ndarray, Task, RobotParameters]:
    """The distinct genomes of the experiment's finished trials (their population
    snapshots, or their final populations), and their world's task and robot."""
    genomes, task, robot = [], None, None
    with Store(database, readonly=True) as store:
        if pool == "snapshots" and store.compact_of is not None:
            raise SystemExit(
                f"{database} is a compact store without the population snapshots this needs; "
                "regenerate the full store (docs/replication.md), or --pool final"
            )
        for row in store.trials(experiment):
            if row.status != "done":
                continue
            config = stored_trial_config(row.config_json)
            task, robot = config.task, config.robot
            if pool == "final":
                genomes.append(store.result(row.id)["final_genomes"])
            else:
                genomes.extend(snapshot["genomes"] for snapshot in store.snapshots(row.id))
    if task is None or robot is None:
        raise SystemExit("no finished trials")
    return np.unique(np.vstack(genomes), axis=0), task, robot


def print_shown_table(
    args: argparse.Namespace,
    behaviors: Behaviors,
    chosen: np.ndarray,
    crowd: TrialConfig | None,
    heading: str,
) -> None:
    """The held-out Spearman after each ``--shown`` M, per model; with a crowd, a row
    for the one noiseless surrogate and one for the crowd, on the same draws."""
    trained_on = "eq. 4's scores" if args.target == "eq4" else "-dEdge itself (what-if)"
    if args.comparisons and args.target == "eq4":
        trained_on += f", {args.comparisons} comparisons a policy"
    print(f"{heading}; trained on {trained_on}")
    taught: list[tuple[int, float, float]] = []
    teachers: dict[str, Callable[[np.ndarray, int], np.ndarray] | None] = {"": None}
    if crowd is not None:
        print(
            f"one: the noiseless eq. 8 surrogate, 1 answer a pair; crowd: {describe_crowd(crowd)}"
        )
        teachers = {
            "one": None,
            "crowd": crowd_teacher(crowd, behaviors, chosen, args.seed, taught),
        }
    column = "teacher  " if crowd is not None else ""
    print("condition   hidden  " + column + "  ".join(f"m={m:<4d}" for m in args.shown))
    for condition in LEARNABILITY_CONDITIONS:
        for hidden in [1] if condition in FIXED_SIZE else args.hidden:
            for name, teacher in teachers.items():
                rhos = [
                    held_out_spearman(
                        behaviors,
                        condition,
                        m,
                        hidden=hidden,
                        seed=args.seed,
                        iterations=args.iterations,
                        target=args.target,
                        comparisons=args.comparisons,
                        teacher=teacher,
                    )
                    for m in args.shown
                ]
                shown = "-" if condition in FIXED_SIZE else hidden
                label = f"{name:7s}  " if crowd is not None else ""
                print(f"{condition:11s} {shown:>6}  {label}" + "  ".join(f"{r:6.2f}" for r in rhos))
    if taught:
        # what the crowd's answers give the models to learn, over every draw above
        for what, index in (("answers a pair", 1), ("scores' Spearman with -dEdge", 2)):
            means = [np.mean([t[index] for t in taught if t[0] == m]) for m in args.shown]
            print(f"crowd's {what} (shown): " + "  ".join(f"{v:.2f}" for v in means))


def main() -> None:
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("database")
    parser.add_argument("--experiment", required=True)
    parser.add_argument(
        "--pool",
        choices=("snapshots", "final"),
        default="snapshots",
        help="the trials' population snapshots (a full store's) or final populations",
    )
    parser.add_argument("--policies", type=int, default=900)
    parser.add_argument("--iterations", type=int, default=3000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--photosensors", choices=("isotropic", "directional"), default="isotropic")
    parser.add_argument(
        "--hidden", type=int, nargs="+", default=[3], help="hidden units to try (paper: 3)"
    )
    parser.add_argument(
        "--shown", type=int, nargs="+", help="train on a tournament among M policies instead"
    )
    parser.add_argument(
        "--target",
        choices=("eq4", "d-edge"),
        default="eq4",
        help="with --shown: train on eq. 4's scores (the loop's) or on -dEdge itself (what-if)",
    )
    parser.add_argument(
        "--comparisons",
        type=positive_int,
        metavar="K",
        help="with --shown: each shown policy compared with K earlier ones only "
        "(comparisons_per_policy), scores from the incomplete matrix",
    )
    parser.add_argument(
        "--crowd",
        metavar="FILE.toml|" + "|".join(CROWD_PRESETS),
        help="with --shown: beside each row, the tournament as this crowd of surrogates "
        "answers it (a file's crowd = [...], as a trial's; docs/crowds.md)",
    )
    parser.add_argument(
        "--crowd-answers",
        type=positive_int,
        metavar="K",
        help="with --crowd: each pair closes after the quickest K members' answers",
    )
    parser.add_argument(
        "--oracle-noise", type=float, nargs="+", metavar="S", help="the noisy oracle's accuracy"
    )
    args = parser.parse_args()
    crowd = None
    if args.crowd_answers is not None and args.crowd is None:
        parser.error("--crowd-answers needs --crowd")
    if args.crowd is not None:
        if not args.shown or args.target != "eq4" or args.comparisons:
            parser.error(
                "--crowd needs --shown, and answers a full tournament (no --target "
                "d-edge, no --comparisons)"
            )
        try:
            crowd = crowd_config(args.crowd, args.crowd_answers)
        except ConfigError as error:
            parser.error("; ".join(error.problems))
    rng = np.random.default_rng(args.seed)
    pool, task, robot = read_pool(args.database, args.experiment, args.pool)
    chosen = pool[rng.choice(len(pool), size=min(args.policies, len(pool)), replace=False)]
    behaviors = evaluate(chosen, task, robot, pose_every=task.half_step)
    if args.photosensors == "directional":
        behaviors = reread(behaviors, task)
    kind = "directional (what-if)" if args.photosensors == "directional" else "the world's"
    for sigma in args.oracle_noise or []:
        rhos = [
            spearmanr(behaviors.d_edge, behaviors.d_edge + sigma * noise).statistic
            for noise in (policy_noise(behaviors.d_edge, behaviors.d_end, key) for key in range(5))
        ]
        print(f"oracle_noise {sigma:g}: Spearman with -dEdge {np.mean(rhos):.2f}")
    source = " (final populations)" if args.pool == "final" else ""
    heading = f"{len(chosen)} distinct policies from {args.experiment}{source}; {kind} photosensors"
    if args.shown:
        print_shown_table(args, behaviors, chosen, crowd, heading)
        return
    order = rng.permutation(len(chosen))
    train, test = order[: 2 * len(order) // 3], order[2 * len(order) // 3 :]
    target = -behaviors.d_edge  # higher is better, like a score
    print(
        f"{len(chosen)} distinct policies from {args.experiment}{source}; train {len(train)}, "
        f"test {len(test)}; {kind} photosensors; "
        f"dEdge range {behaviors.d_edge.min():.2f}..{behaviors.d_edge.max():.2f}"
    )
    print("condition   hidden  held-out spearman(prediction, -dEdge)")
    scaled = (target - target.min()) / (target.max() - target.min())
    for condition in LEARNABILITY_CONDITIONS:
        x = features(behaviors, "half", condition)
        for hidden in [1] if condition in FIXED_SIZE else args.hidden:
            config = UserModelConfig(condition=condition, hidden=hidden)
            model = learned_model(config, seed=args.seed)
            model.fit_scaling(x)
            model.train(x[train], scaled[train], args.iterations)
            rho = spearmanr(model.predict(x[test]), target[test]).statistic
            shown = "-" if condition in FIXED_SIZE else hidden
            print(f"{condition:11s} {shown:>6}  {rho:.2f}")


if __name__ == "__main__":
    main()
