"""How well did each trial's user model learn its surrogate user's strategy?

For every finished PPL and FS-PPL trial of an experiment, re-simulates the final
population and prints the Spearman rank correlation between the user model's
predicted scores and the surrogate's own criterion (-(dEdge + dEnd) / 2 for PPL,
eq. 5; -dEdge for FS-PPL, eq. 8), with the population's best dEdge and dEnd.
A correlation near 1 means the model ranks the robots as the user would.

    python scripts/model_agreement.py results/paper.db --experiment paper-g150
"""

from __future__ import annotations

import argparse
import pickle
from collections import defaultdict

import numpy as np
from scipy.stats import spearmanr

from prefevo.config import stored_trial_config
from prefevo.robot.evaluate import evaluate
from prefevo.store import Store
from prefevo.users.model import features
from prefevo.users.oracle import OracleModel
from prefevo.variants import variant


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("database")
    parser.add_argument("--experiment", required=True)
    args = parser.parse_args()
    rows_by_cell: dict[tuple[str, str], list[tuple[float, float, float]]] = defaultdict(list)
    with Store(args.database, readonly=True) as store:
        if store.compact_of is not None:
            raise SystemExit(
                f"{args.database} is a compact store without the pickled user models this needs; "
                "regenerate the full store (docs/replication.md)"
            )
        for row in store.trials(args.experiment):
            if row.status != "done" or row.variant == "fs":
                continue
            config = stored_trial_config(row.config_json)
            result = store.result(row.id)
            model = pickle.loads(result["user_model"])
            b = evaluate(result["final_genomes"], config.task, config.robot)
            v = variant(row.variant)
            assert v.model_inputs is not None
            if isinstance(model, OracleModel):  # reads what the robots did, not the sensors
                predicted = model.predict(b.d_edge, b.d_end)
            else:
                predicted = model.predict(features(b, v.model_inputs, config.user_model))
            criterion = -b.d_edge if row.variant == "fs-ppl" else -(b.d_edge + b.d_end) / 2
            rho = spearmanr(predicted, criterion).statistic
            rows_by_cell[(row.variant, str(row.user_model))].append(
                (float(rho), float(b.d_edge.min()), float(b.d_end.min()))
            )
    print("variant  model       trials  spearman(mean)  best dEdge(mean)  best dEnd(mean)")
    for (name, condition), values in sorted(rows_by_cell.items()):
        a = np.array(values)
        print(
            f"{name:8s} {condition:11s} {len(a):6d}  {np.nanmean(a[:, 0]):14.2f}  "
            f"{a[:, 1].mean():16.2f}  {a[:, 2].mean():15.2f}"
        )


if __name__ == "__main__":
    main()
