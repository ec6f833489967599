"""What decides FS-PPL's quality in a calibration's final populations: score or fitness?

For every FS-PPL trial of a `prefevo calibrate` experiment (or any experiment), the
final population is re-simulated and scored by the trial's own user model as it was
at the end (the stored model: frozen since the user stopped). The script prints the
spread of the model's score and of the fitness across the population, and the
member best by quality (f * s, the product) beside the fittest member: where the
two differ, the score's gradient, not fitness, decides.

Usage: ``python scripts/final_quality.py calibration.db EXPERIMENT``
"""

from __future__ import annotations

import argparse
import pickle

import numpy as np

from prefevo.config import stored_trial_config
from prefevo.robot.evaluate import evaluate
from prefevo.store import Store
from prefevo.users.model import features
from prefevo.users.oracle import OracleModel


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("database")
    parser.add_argument("experiment")
    args = parser.parse_args()
    with Store(args.database, readonly=True) as store:
        for row in store.trials(args.experiment):
            if row.variant != "fs-ppl" or row.status != "done":
                continue
            result = store.result(row.id)
            config = stored_trial_config(row.config_json)
            b = evaluate(result["final_genomes"], config.task, config.robot)
            model = pickle.loads(result["user_model"])  # our own store's model, trusted
            if isinstance(model, OracleModel):
                score = model.predict(b.d_edge, b.d_end)
            else:
                score = model.predict(features(b, "half", config.user_model))
            score = np.clip(score, 0.0, 1.0)
            if config.combine == "product":  # the stored qualities are these, bit for bit
                assert np.array_equal(b.fitness * score, result["final_qualities"]), row.id
            best, fittest = int(np.argmax(b.fitness * score)), int(np.argmax(b.fitness))
            print(
                f"trial {row.id} ({row.user_model}, user stopped at {row.user_stopped_at}): "
                f"score {score.min():.2f}-{score.max():.2f}, "
                f"fitness {b.fitness.min():.3f}-{b.fitness.max():.3f}; "
                f"best by quality: s {score[best]:.2f} f {b.fitness[best]:.3f} "
                f"dEdge {b.d_edge[best]:.2f} dEnd {b.d_end[best]:.2f}; "
                f"fittest: s {score[fittest]:.2f} f {b.fitness[fittest]:.3f} "
                f"dEdge {b.d_edge[fittest]:.2f} dEnd {b.d_end[fittest]:.2f}"
            )


if __name__ == "__main__":
    main()
