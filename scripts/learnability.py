"""Can the user model's inputs tell where the robot is? A check with plenty of data.

Re-simulates the policies stored in an experiment's population snapshots, then
fits the user-model architecture (6 inputs at T/2, 3 logistic hidden units, as
FS-PPL's; or without hidden layer, or without the compass) to dEdge (eq. 6, the
FS-PPL surrogate's criterion) on two thirds of them and reports the Spearman rank
correlation on the other third. High held-out correlation with many examples means
the sensors do encode the robot's place at T/2 and a failing trial lacked
preferences; low means the inputs themselves alias the places.

    python scripts/learnability.py results/paper.db --experiment paper-g150
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.stats import spearmanr

from prefevo.config import TrialConfig
from prefevo.robot.evaluate import evaluate
from prefevo.store import Store
from prefevo.users.model import UserModel, UserModelConfig, features


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("database")
    parser.add_argument("--experiment", required=True)
    parser.add_argument("--policies", type=int, default=900)
    parser.add_argument("--iterations", type=int, default=3000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    genomes, task = [], None
    with Store(args.database, readonly=True) as store:
        for row in store.trials(args.experiment):
            if row.status != "done":
                continue
            task = TrialConfig.model_validate_json(row.config_json).task
            for snapshot in store.snapshots(row.id):
                genomes.append(snapshot["genomes"])
    if task is None:
        raise SystemExit("no finished trials")
    pool = np.unique(np.vstack(genomes), axis=0)
    chosen = pool[rng.choice(len(pool), size=min(args.policies, len(pool)), replace=False)]
    behaviors = evaluate(chosen, task)
    order = rng.permutation(len(chosen))
    train, test = order[: 2 * len(order) // 3], order[2 * len(order) // 3 :]
    target = -behaviors.d_edge  # higher is better, like a score
    print(
        f"{len(chosen)} distinct policies from {args.experiment}; train {len(train)}, "
        f"test {len(test)}; dEdge range {behaviors.d_edge.min():.2f}..{behaviors.d_edge.max():.2f}"
    )
    print("condition   held-out spearman(prediction, -dEdge)")
    for condition in ("mlp", "linear", "no-compass"):
        x = features(behaviors, "half", condition)
        model = UserModel(UserModelConfig(condition=condition), seed=args.seed)
        model.fit_scaling(x)
        scaled = (target - target.min()) / (target.max() - target.min())
        model.train(x[train], scaled[train], args.iterations)
        rho = spearmanr(model.predict(x[test]), target[test]).statistic
        print(f"{condition:11s} {rho:.2f}")


if __name__ == "__main__":
    main()
