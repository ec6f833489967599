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
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
from scipy.stats import spearmanr

from prefevo.cli.argtypes import positive_int
from prefevo.config import stored_trial_config
from prefevo.robot import sensors
from prefevo.robot.evaluate import Behaviors, evaluate
from prefevo.run.calibrate import FIXED_SIZE, LEARNABILITY_CONDITIONS, held_out_spearman
from prefevo.store import Store
from prefevo.task import Task
from prefevo.users.model import UserModelConfig, features
from prefevo.users.oracle import policy_noise
from prefevo.users.registry import learned_model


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("database")
    parser.add_argument("--experiment", required=True)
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
        "--oracle-noise", type=float, nargs="+", metavar="S", help="the noisy oracle's accuracy"
    )
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    genomes, task, robot = [], None, None
    with Store(args.database, readonly=True) as store:
        if store.compact_of is not None:
            raise SystemExit(
                f"{args.database} is a compact store without the population snapshots this needs; "
                "regenerate the full store (docs/replication.md)"
            )
        for row in store.trials(args.experiment):
            if row.status != "done":
                continue
            config = stored_trial_config(row.config_json)
            task, robot = config.task, config.robot
            for snapshot in store.snapshots(row.id):
                genomes.append(snapshot["genomes"])
    if task is None or robot is None:
        raise SystemExit("no finished trials")
    pool = np.unique(np.vstack(genomes), axis=0)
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
    if args.shown:
        trained_on = "eq. 4's scores" if args.target == "eq4" else "-dEdge itself (what-if)"
        if args.comparisons and args.target == "eq4":
            trained_on += f", {args.comparisons} comparisons a policy"
        print(
            f"{len(chosen)} distinct policies from {args.experiment}; {kind} photosensors; "
            f"trained on {trained_on}"
        )
        print("condition   hidden  " + "  ".join(f"m={m:<4d}" for m in args.shown))
        for condition in LEARNABILITY_CONDITIONS:
            for hidden in [1] if condition in FIXED_SIZE else args.hidden:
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
                    )
                    for m in args.shown
                ]
                shown = "-" if condition in FIXED_SIZE else hidden
                print(f"{condition:11s} {shown:>6}  " + "  ".join(f"{r:6.2f}" for r in rhos))
        return
    order = rng.permutation(len(chosen))
    train, test = order[: 2 * len(order) // 3], order[2 * len(order) // 3 :]
    target = -behaviors.d_edge  # higher is better, like a score
    print(
        f"{len(chosen)} distinct policies from {args.experiment}; train {len(train)}, "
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
