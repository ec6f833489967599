"""Validated configuration of a trial; every problem is reported together.

Built once at the edge (CLI flags, TOML files, HTTP bodies) with
:func:`trial_config`; the library below receives only valid, frozen values.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from prefevo.errors import ConfigError, format_validation_error
from prefevo.task import Task
from prefevo.users.model import Condition
from prefevo.users.query import Strategy
from prefevo.variants import VariantName

Probability = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
PositiveFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]


class TrialConfig(BaseModel):
    """Everything that determines a trial's result (with the seed, bit for bit)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    variant: VariantName = "fs-ppl"
    """fs (fitness only), ppl (user model only) or fs-ppl (both)."""
    user_model: Condition = "mlp"
    """Fig. 3 condition: mlp (a), linear (b) or no-compass (c). Ignored by fs."""
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    generations: Annotated[int, Field(ge=1, le=1_000_000)] = 300
    """Budget in generations (the default lets FS-PPL get around the barrier)."""
    cpu_seconds: PositiveFloat | None = None
    """Optional budget in CPU seconds, as the paper's 9 hours; the trial stops at
    whichever budget runs out first. A CPU budget depends on the machine's speed,
    so only generation budgets reproduce bit for bit across machines."""
    population: Annotated[int, Field(ge=2, le=100_000)] = 30
    mutation_rate: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = 0.1
    mutation_sigma: PositiveFloat = 0.5
    query_interval: Annotated[int, Field(ge=1)] = 10
    """Generations between two new policies shown to the user (paper: 10)."""
    query_strategy: Strategy = "highest-score"
    committee_size: Annotated[int, Field(ge=2, le=50)] = 5
    """Models in the committee of query_strategy = committee."""
    combine: Literal["product", "mean"] = "product"
    """How FS-PPL folds fitness f and the model's score s (clipped to [0, 1]) into one
    objective: f * s or (f + s) / 2."""
    noise: Probability = 0.0
    """Surrogate: probability of preferring the worse policy."""
    latency: Annotated[int, Field(ge=1, le=10_000_000)] = 100
    """Surrogate: training iterations while the user considers a pair."""
    fatigue: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 0.0
    """Surrogate: extra iterations per answer already given."""
    stop_rule: Literal["shown", "any"] = "shown"
    """FS-PPL's surrogate stops once a robot gets past the barrier (y > task.cleared_y):
    a robot it was shown ("shown", the default: a user judges what they see), or any
    robot the search simulated ("any", the paper's literal wording). See
    docs/method.md for why the default is "shown"."""
    train_burst: Annotated[int, Field(ge=1, le=100_000)] = 10
    """Iterations per training burst between two polls of the user."""
    train_after_round: Annotated[int, Field(ge=0, le=10_000_000)] = 100
    """Iterations on the updated scores c once a query round ends, before evolution
    goes on (the paper does not say; without it the first ten generations would be
    steered by a model never trained on c)."""
    hidden: Annotated[int, Field(ge=1, le=1000)] = 3
    learning_rate: PositiveFloat = 0.01
    standardize_inputs: bool = True
    """Z-score the user model's inputs against the first generation (see UserModelConfig)."""
    checkpoint_every: Annotated[int, Field(ge=1)] = 10
    """Generations between two checkpoints."""
    task: Task = Task()

    @model_validator(mode="after")
    def _population_fits_queries(self) -> TrialConfig:
        if self.variant != "fs" and self.population < 2:
            raise ValueError("preference variants need a population of at least 2")
        return self


def trial_config(raw: dict, source: str = "trial") -> TrialConfig:
    """Validate a mapping into a TrialConfig, raising ConfigError listing every problem."""
    try:
        return TrialConfig.model_validate(raw)
    except ValidationError as error:
        raise ConfigError(format_validation_error(error, prefix=source)) from None
