"""The names every part of prefevo needs, in a module that imports nothing heavy.

Variants, user-model conditions and worlds' names: the CLI's choices, the
analysis's orders and the configs' types all derive from these, so that reading a
results database or building the command line loads neither MuJoCo nor scikit-learn.
"""

from __future__ import annotations

from typing import Literal

VariantName = Literal["fs", "ppl", "fs-ppl"]
VARIANTS: tuple[VariantName, ...] = ("fs", "ppl", "fs-ppl")
"""The paper's three search variants (section 2), in its order."""

Condition = Literal["mlp", "linear", "no-compass", "oracle", "gp", "ensemble"]
PAPER_CONDITIONS: tuple[Condition, ...] = ("mlp", "linear", "no-compass")
"""The learned user models of Fig. 3 (a), (b) and (c)."""
ORACLE: Condition = "oracle"
"""A user model that knows the surrogate's rule exactly (prefevo.users.oracle): the
upper bound of what learning can give, shown beside the learned models."""
GP: Condition = "gp"
"""A Gaussian process user model (prefevo.users.gp), beyond the paper: a learner made
for few examples, with its own uncertainty."""
ENSEMBLE: Condition = "ensemble"
"""An ensemble of five 6-16-1 networks (prefevo.users.ensemble), beyond the paper: its
members' mean predicts, their disagreement is its uncertainty."""
LEARNED_CONDITIONS: tuple[Condition, ...] = (*PAPER_CONDITIONS, GP, ENSEMBLE)
"""Every user model that learns from the user's answers."""
UNCERTAIN_CONDITIONS: tuple[Condition, ...] = (GP, ENSEMBLE)
"""The user models that know their uncertainty (``predict_std``), for the query
strategy ``uncertain-best``."""
CONDITIONS: tuple[Condition, ...] = (*PAPER_CONDITIONS, ORACLE, GP, ENSEMBLE)
"""Every user-model condition; a grid trial's seed depends on its index here, so a
new condition goes at the end (the stored grids' seeds stay theirs)."""

WORLD_NAMES: tuple[str, ...] = ("v1", "v2")
"""The named worlds of prefevo.world (a test checks that the two agree)."""
DEFAULT_WORLD = "v1"
"""The world new trials and experiments use unless they name one."""

Inputs = Literal["half", "half_and_end"]
"""Which sensor readings a user model sees: at T/2 (FS-PPL), or at T/2 and T (PPL)."""

Rule = Literal["edge_and_end", "edge"]
"""The surrogate user's criterion: eq. 5 (dEdge at T/2 and dEnd at T, PPL) or
eq. 8 (dEdge only, FS-PPL)."""

Strategy = Literal["highest-score", "committee", "random", "uncertain-best"]
STRATEGIES: tuple[Strategy, ...] = ("highest-score", "committee", "random", "uncertain-best")
"""How the next policy to show is chosen: the model's highest score (the paper),
a committee's disagreement, a draw among the members not shown (an instrument), or
the most uncertain of the best-scored (a Gaussian process's standard deviation)."""

Combine = Literal["product", "mean", "handover", "relay"]
COMBINES: tuple[Combine, ...] = ("product", "mean", "handover", "relay")
"""How FS-PPL folds fitness and the model's score into one objective (prefevo.config)."""

StopRule = Literal["shown", "any"]
STOP_RULES: tuple[StopRule, ...] = ("shown", "any")
"""When FS-PPL's surrogate stops: a robot it was shown got past the barrier, or any."""

SearchName = Literal["afpo", "cma-es", "map-elites", "cma-mae", "local-competition", "nsga2"]
SEARCHES: tuple[SearchName, ...] = (
    "afpo",
    "cma-es",
    "map-elites",
    "cma-mae",
    "local-competition",
    "nsga2",
)
"""The searches (TrialConfig.search): the paper's AFPO; CMA-ES (extra ``search``); the
quality-diversity searches on pyribs (extra ``qd``, prefevo.search.quality_diversity);
NSGA-II on the trial's objectives, no age (prefevo.search.nsga2)."""
QD_SEARCHES: tuple[SearchName, ...] = ("map-elites", "cma-mae", "local-competition")

Objective = Literal["quality", "fitness", "user", "novelty"]
OBJECTIVES: tuple[Objective, ...] = ("quality", "fitness", "user", "novelty")
"""AFPO's quality objectives beside age, NSGA-II's without it (TrialConfig.objectives):
the variant's quality (eq. 2, the paper's one), fitness (eq. 1), the user model's score,
novelty (Lehman and Stanley's, prefevo.search.novelty)."""

Descriptor = Literal["end", "half_and_end"]
DESCRIPTORS: tuple[Descriptor, ...] = ("end", "half_and_end")
"""A behaviour descriptor: the torso's (x, y) at T (Lehman and Stanley's), or at T/2 and
T (the moments the paper's user model reads)."""

PREFERENCE_VARIANTS: tuple[VariantName, ...] = ("ppl", "fs-ppl")
"""The variants with a user (a person can serve only these)."""

PERSON_USER = "person"
"""``trials.user_model`` of a trial whose user is a person (``prefevo serve``): not one
of the surrogate's conditions, so the analysis keeps it apart from them. What the
search learned with is in the trial's ``config_json`` (its ``user_model``)."""
PERSON_EXPERIMENT = "person"
"""The experiment a person's session joins unless ``prefevo serve --experiment`` names
another."""
