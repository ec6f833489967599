"""Validated configuration of a trial; every problem is reported together.

Built once at the edge (CLI flags, TOML files, HTTP bodies) with
:func:`trial_config`; the library below receives only valid, frozen values.
"""

from __future__ import annotations

import json
import math
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SerializerFunctionWrapHandler,
    ValidationError,
    field_validator,
    model_serializer,
    model_validator,
)

from prefevo.errors import ConfigError, format_validation_error
from prefevo.robot.parameters import RobotParameters
from prefevo.task import Task
from prefevo.vocabulary import (
    QD_SEARCHES,
    UNCERTAIN_CONDITIONS,
    Combine,
    Condition,
    Descriptor,
    Objective,
    Rule,
    SearchName,
    StopRule,
    Strategy,
    VariantName,
)
from prefevo.world import DEFAULT_WORLD, LEGACY_WORLD, WORLDS, world_named

Probability = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
PositiveFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]


class NoveltySettings(BaseModel):
    """Novelty's descriptor and archive (prefevo.search.novelty; defaults: Lehman and
    Stanley's hard maze)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    descriptor: Descriptor = "end"
    """The torso's (x, y) at T (``end``), or at T/2 and T (``half_and_end``). Under
    fresh starts, the mean over the evaluation's starts."""
    k: Annotated[int, Field(ge=1, le=10_000)] = 15
    """Nearest neighbours, among the archive and the population, a novelty averages."""
    threshold: PositiveFloat = 1.0
    """The archive's initial threshold, in metres."""
    stall_generations: Annotated[int, Field(ge=1, le=1_000_000)] = 10
    """Generations without an addition after which the threshold is lowered."""
    lower_by: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = 0.95
    raise_above: Annotated[int, Field(ge=0, le=1_000_000)] = 4
    """More additions than this in one generation raise the threshold."""
    raise_by: Annotated[float, Field(ge=1.0, le=100.0, allow_inf_nan=False)] = 1.2


MIN_CELL_SIDE = 0.1
"""The finest grid cell over the arena, in metres: on v2's 13.2 m x 10.8 m arena, cells
of 0.1 m are already 14,256, twice the peers' 7,000 runs a trial; a finer map than that
measures the budget, not the search."""


class QualityDiversitySettings(BaseModel):
    """The quality-diversity searches' settings (prefevo.search.quality_diversity)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    cells: tuple[Annotated[int, Field(ge=1, le=1000)], Annotated[int, Field(ge=1, le=1000)]] = (
        20,
        20,
    )
    """The grid's cells over the arena's x and y (Task.arena)."""
    sigma: PositiveFloat = 0.2
    """Gaussian mutation's standard deviation (map-elites, local-competition), or the
    CMA-ES emitter's initial step size (cma-mae)."""
    learning_rate: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = 0.01
    """CMA-MAE's archive learning rate (alpha)."""
    k: Annotated[int, Field(ge=1, le=10_000)] = 15
    """Local competition's nearest neighbours."""
    novelty_threshold: PositiveFloat = 1.0
    """Local competition's archive threshold, in metres."""
    reevaluated: Annotated[int, Field(ge=0, le=1_000_000)] = 0
    """map-elites under fresh starts: elites run again each generation, of the batch's
    ``population`` (0: the naive archive; prefevo.search.quality_diversity)."""


MAX_CROWD = 100
"""The most surrogates a crowd holds (TrialConfig.crowd)."""
LONE_SURROGATE = ("noise", "latency", "fatigue")
"""The one surrogate's traits, which a crowd's members set each for themselves."""


class CrowdMember(BaseModel):
    """One surrogate user of a crowd (TrialConfig.crowd, prefevo.users.crowd): the
    paper's surrogate (section 2.2.3) with traits of its own."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    rule: Rule | None = None
    """What it prefers: eq. 5 (``edge_and_end``) or eq. 8 (``edge``); None: the trial's
    surrogate's (PPL's eq. 5, FS-PPL's ``fs_ppl_prefers``)."""
    noise: Probability = 0.0
    """The probability of preferring the worse policy."""
    latency: Annotated[int, Field(ge=1, le=10_000_000)] = 100
    """Training iterations while it considers a pair."""
    fatigue: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 0.0
    """Extra iterations per pair it was asked before."""
    skip: Annotated[float, Field(ge=0.0, lt=1.0, allow_inf_nan=False)] = 0.0
    """The probability of giving no answer to a pair (B-Pref's skipping teacher): the
    pair gets none from it, neither a preference nor "can't tell"."""


class TrialConfig(BaseModel):
    """Everything that determines a trial's result (with the seed, bit for bit)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    variant: VariantName = "fs-ppl"
    """fs (fitness only), ppl (user model only) or fs-ppl (both)."""
    user_model: Condition = "mlp"
    """Fig. 3 condition: mlp (a), linear (b) or no-compass (c); or oracle, the
    surrogate's own rule on eq. 4's scale (prefevo.users.oracle), the upper bound of
    what learning can give. Ignored by fs."""
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    generations: Annotated[int, Field(ge=1, le=1_000_000)] = 300
    """Budget in generations (the default lets FS-PPL get around the barrier)."""
    cpu_seconds: PositiveFloat | None = None
    """Optional budget in CPU seconds, as the paper's 9 hours; the trial stops at
    whichever budget runs out first. A CPU budget depends on the machine's speed,
    so only generation budgets reproduce bit for bit across machines."""
    evaluations: Annotated[int, Field(ge=1, le=10_000_000_000)] | None = None
    """Optional budget in simulated runs: the trial stops after the first generation
    that reaches it (or at ``generations``, whichever comes first). The yardstick of
    searches that run different numbers a generation (docs/measurements/peers.md):
    AFPO with more objectives replaces fewer members, a quality-diversity batch is
    fixed. Counted as the ``evaluations`` of the trial's records."""
    final_choice_starts: Annotated[int, Field(ge=0, le=1000)] = 0
    """Beyond the paper: 0 (the paper's), the trial's final robot is the member of its
    final population with the least stored dEnd; K, every member is run again from K
    validation starts and the least mean dEnd is taken (prefevo.run.final_choice).
    Costs K runs a member, at the trial's end, beside ``evaluations``."""
    search: SearchName = "afpo"
    """The search: the paper's Age-Fitness Pareto Optimization, or, beyond the paper,
    CMA-ES (prefevo.search.cmaes, extra ``search``) with the same qualities, users and
    query schedule; its population is the distribution's mean and ``population - 1``
    samples a generation. ``map-elites``, ``cma-mae`` and ``local-competition``:
    quality-diversity on pyribs (prefevo.search.quality_diversity, extra ``qd``) with
    the variant's quality as the objective; ``population`` is the batch a generation.
    ``nsga2``: NSGA-II (prefevo.search.nsga2) on ``objectives`` (at least two) with no
    age, ``population`` parents and as many offspring a generation (the trial keeps
    twice ``population`` members, and its final population is the parents survival
    keeps), AFPO's mutation; under fresh starts the parents run again from each
    generation's starts with the offspring (Mouret and Doncieux 2012)."""
    qd: QualityDiversitySettings = QualityDiversitySettings()
    """The quality-diversity searches' settings (ignored by afpo and cma-es)."""
    cma_sigma: PositiveFloat = 1.0
    """CMA-ES's initial step size (ignored by the other searches)."""
    objectives: tuple[Objective, ...] = ("quality",)
    """AFPO's objectives beside age (eq. 3), beyond the paper: ``quality`` (the
    variant's, eq. 2: the paper's one), ``fitness`` (eq. 1), ``user`` (the user model's
    score, clipped to [0, 1]), ``novelty`` (prefevo.search.novelty). ``["novelty"]`` with
    fs is novelty search; ``["fitness", "novelty"]`` Mouret and Doncieux's (their own
    recipe, NSGA-II with no age: ``search = "nsga2"``, which needs two at least); with
    fs-ppl, ``["fitness", "novelty", "user"]`` the paper's future work (section 4)."""
    novelty: NoveltySettings = NoveltySettings()
    """Novelty's descriptor and archive (used where ``objectives`` has novelty)."""
    min_replaced: Annotated[int, Field(ge=1)] | None = None
    """AFPO's members replaced a generation at least (SearchConfig.min_replaced): None
    is 1 with one quality objective (the paper's rule) and half the population
    with more, where most members are on the front (NSGA-II's turnover)."""
    population: Annotated[int, Field(ge=2, le=100_000)] = 30
    mutation_rate: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = 0.1
    mutation_sigma: PositiveFloat = 0.5
    query_interval: Annotated[int, Field(ge=1)] = 10
    """Generations between two new policies shown to the user (paper: 10)."""
    query_strategy: Strategy = "highest-score"
    committee_size: Annotated[int, Field(ge=2, le=50)] = 5
    """Models in the committee of query_strategy = committee."""
    combine: Combine = "product"
    """How FS-PPL folds fitness f and the model's score s (clipped to [0, 1]) into one
    objective: ``product`` f * s, ``mean`` (f + s) / 2, or ``handover``: f * s while
    the user answers, and once the user has stopped f * min(1, s / s*), s* the score
    the model gives the shown policies that got past the barrier (their highest):
    among the policies the model rates as highly as one that cleared the barrier,
    fitness alone decides, as section 2.3 says it does after the stop ("among
    policies that get the robot beyond the barrier, the fitness function will favor
    those that get closer to the target object"). ``relay``, an instrument beyond the
    paper: s alone while the user answers, f alone once the user has stopped (the
    user steers, then hands the search over to fitness: section 2.3's division of
    labour with nothing of the frozen model left in the quality)."""
    fs_ppl_prefers: Rule = "edge"
    """What FS-PPL's surrogate prefers: the paper's eq. 8 (``edge``, dEdge only), or
    eq. 5 (``edge_and_end``, PPL's criterion: dEdge and dEnd; its learned model then
    reads the sensors at T as well as at T/2, prefevo.variants.trial_variant). An
    instrument beyond the paper. Ignored by fs and ppl, so that an experiment's
    [trial] can set it for a grid of all three."""
    comparisons_per_policy: Annotated[int, Field(ge=1, le=10_000)] | None = None
    """Beyond the paper: each new policy is compared with this many of the policies
    shown before it (drawn from the trial's query stream) instead of all of them, and
    eq. 4 is generalised to the incomplete matrix (prefevo.users.preferences.scores).
    None: the paper's full tournament, m - 1 answers for the m-th policy shown."""
    oracle_noise: Annotated[float, Field(ge=0.0, le=1000.0, allow_inf_nan=False)] = 0.0
    """The oracle user model's error, in metres: the standard deviation of what it
    adds to each policy's criterion, the same for a policy every time (an
    instrument: an oracle as inaccurate as a learned model; prefevo.users.oracle).
    0 reads the criterion exactly. Ignored by the learned models and by fs, so that
    an experiment's [trial] can set it for a grid with oracle and learned rows."""
    oracle_reads: Literal["preferences", "criterion"] = "preferences"
    """What the oracle user model scores by: eq. 4's scores of the answers
    ("preferences", the default: prefevo.users.oracle), or, a further instrument, the
    surrogate's criterion itself, 1 / (1 + criterion), for every policy from the start
    ("criterion": perfect information, no learning from a few shown policies).
    Ignored by the learned models and by fs."""
    noise: Probability = 0.0
    """Surrogate: probability of preferring the worse policy."""
    latency: Annotated[int, Field(ge=1, le=10_000_000)] = 100
    """Surrogate: training iterations while the user considers a pair."""
    fatigue: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 0.0
    """Surrogate: extra iterations per answer already given."""
    crowd: Annotated[tuple[CrowdMember, ...], Field(max_length=MAX_CROWD)] = ()
    """Beyond the paper (its last line of future work, "combining interactions from
    multiple users"): surrogates who all answer for this trial (prefevo.users.crowd),
    each pair by every member, their answers accumulated in P. Empty (the default):
    the one surrogate of ``noise``, ``latency`` and ``fatigue``. Ignored by fs."""
    crowd_answers: Annotated[int, Field(ge=1, le=MAX_CROWD)] | None = None
    """A pair closes once this many members have answered it (the quickest, by their
    latency); None: once every member has answered or skipped it."""
    stop_rule: StopRule = "shown"
    """FS-PPL's surrogate stops once a robot gets past the barrier (y > task.cleared_y):
    a robot it was shown ("shown", the default: a user judges what they see), or any
    robot the search simulated ("any", the paper's literal wording). See
    docs/method.md for why the default is "shown"."""
    stop_after_passes: Annotated[int, Field(ge=1, le=1_000_000)] = 1
    """Beyond the paper: FS-PPL's surrogate stops only once this many looks in a row
    got past the barrier: robots it watched one after another ("shown"), or
    generations ("any"). 1 is the paper's rule (the first robot past stops it). Under
    fresh starts a robot gets past from one start by luck long before the search can
    do it from most; a streak reads success, not luck (docs/measurements/search.md).
    A value above the rounds a trial asks makes the user answer to the end."""
    stop_at_generation: Annotated[int, Field(ge=0, le=10_000_000)] | None = None
    """Beyond the paper, an instrument: FS-PPL's user is asked nothing from this
    generation on, whatever it has seen, unless its stop rule stopped it earlier: a
    handover at a fixed budget, the what-if of the probes outside the trial that
    handed over at generation 150 (docs/measurements/search.md). None (the default):
    the stop rule alone. Ignored by PPL and FS, whose users never stop."""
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
    world: str = DEFAULT_WORLD
    """The named world (prefevo.world) that robot and task come from when not given."""
    robot: RobotParameters = WORLDS[DEFAULT_WORLD].robot
    """The robot's physical parameters (the world's unless given)."""
    task: Task = WORLDS[DEFAULT_WORLD].task
    """Geometry and scoring (the world's unless given)."""

    @model_validator(mode="before")
    @classmethod
    def _world_defaults(cls, raw: Any) -> Any:
        # robot and task default to the named world's, not to one fixed world
        if not isinstance(raw, dict) or raw.get("world", DEFAULT_WORLD) not in WORLDS:
            return raw
        named = WORLDS[raw.get("world", DEFAULT_WORLD)]
        raw = dict(raw)
        raw.setdefault("robot", named.robot)
        raw.setdefault("task", named.task)
        for key, value in named.trial.items():  # the search setting it was calibrated with
            raw.setdefault(key, value)
        return raw

    @field_validator("world")
    @classmethod
    def _known_world(cls, name: str) -> str:
        world_named(name)
        return name

    @model_validator(mode="after")
    def _population_fits_queries(self) -> TrialConfig:
        if self.variant != "fs" and self.population < 2:
            raise ValueError("preference variants need a population of at least 2")
        if self.search == "cma-es" and self.population < 3:
            raise ValueError(
                "search = 'cma-es' needs a population of at least 3 (its mean and 2 samples)"
            )
        if not self.objectives or len(set(self.objectives)) != len(self.objectives):
            raise ValueError("objectives must name at least one objective, each once")
        if "user" in self.objectives and self.variant == "fs":
            raise ValueError("objectives: 'user' needs a variant with a user (ppl or fs-ppl)")
        if self.search not in ("afpo", "nsga2") and self.objectives != ("quality",):
            raise ValueError(
                f"objectives = {list(self.objectives)} need search = 'afpo' or 'nsga2' "
                f"({self.search!r} takes the variant's one quality)"
            )
        if self.search == "nsga2" and len(self.objectives) < 2:
            raise ValueError(
                f"search = 'nsga2' needs at least two objectives, got {list(self.objectives)} "
                '(NSGA-II has no age beside them: e.g. objectives = ["fitness", "novelty"])'
            )
        if self.search == "nsga2" and self.min_replaced is not None:
            raise ValueError(
                "min_replaced is AFPO's: search = 'nsga2' makes population offspring a "
                "generation into the slots its survival frees"
            )
        if self.novelty != NoveltySettings() and "novelty" not in self.objectives:
            raise ValueError("novelty settings need 'novelty' in objectives: they set nothing else")
        if self.qd != QualityDiversitySettings() and self.search not in QD_SEARCHES:
            raise ValueError(
                f"qd settings need a quality-diversity search ({', '.join(QD_SEARCHES)}), "
                f"not search = {self.search!r}"
            )
        if self.qd.reevaluated:
            if self.search != "map-elites" or not self.task.fresh_starts:
                raise ValueError(
                    "qd.reevaluated needs search = 'map-elites' and task.fresh_starts "
                    "(from one start an elite runs the same again)"
                )
            if self.qd.reevaluated >= self.population:
                raise ValueError(
                    f"qd.reevaluated must be below the population ({self.population}), "
                    f"got {self.qd.reevaluated}"
                )
        (x_low, x_high), (y_low, y_high) = self.task.arena()
        # the most cells of MIN_CELL_SIDE an axis holds (the epsilon: 13.2 / 0.1 is 131.99...)
        widest = (
            math.floor((x_high - x_low) / MIN_CELL_SIDE + 1e-9),
            math.floor((y_high - y_low) / MIN_CELL_SIDE + 1e-9),
        )
        if self.qd.cells[0] > widest[0] or self.qd.cells[1] > widest[1]:
            raise ValueError(
                f"qd.cells = {list(self.qd.cells)} do not fit the arena "
                f"({x_high - x_low:.1f} m x {y_high - y_low:.1f} m): cells of at least "
                f"{MIN_CELL_SIDE} m make at most [{widest[0]}, {widest[1]}]"
            )
        if self.min_replaced is not None and self.min_replaced >= self.population:
            raise ValueError(
                f"min_replaced must be below the population ({self.population}), "
                f"got {self.min_replaced}"
            )
        self._check_crowd()
        if self.user_model == "oracle" and self.query_strategy == "committee":
            raise ValueError("the oracle user model has no committee to query by")
        if (
            self.variant != "fs"  # FS asks no queries
            and self.query_strategy == "uncertain-best"
            and self.user_model not in UNCERTAIN_CONDITIONS
        ):
            raise ValueError(
                "query_strategy = uncertain-best needs a model that knows its uncertainty: "
                + " or ".join(f'user_model = "{name}"' for name in UNCERTAIN_CONDITIONS)
            )
        return self

    def _check_crowd(self) -> None:
        if self.crowd_answers is not None and self.crowd_answers > len(self.crowd):
            raise ValueError(
                f"crowd_answers = {self.crowd_answers} needs a crowd of at least as many "
                f"members (it has {len(self.crowd)})"
            )
        defaults = {name: TrialConfig.model_fields[name].default for name in LONE_SURROGATE}
        lone = [n for n in LONE_SURROGATE if self.crowd and getattr(self, n) != defaults[n]]
        if lone:
            raise ValueError(
                f"{', '.join(lone)}: the one surrogate's; a crowd's members set their own "
                "(crowd = [{noise = ...}, ...])"
            )

    @model_serializer(mode="wrap")
    def _leave_out_the_exact_oracle(self, handler: SerializerFunctionWrapHandler) -> Any:
        # Every trial stored before oracle_noise existed had an exact oracle: leaving
        # the default out keeps their stored form, so their checkpoints still resume.
        data = handler(self)
        if isinstance(data, dict) and data.get("oracle_noise", 1.0) == 0.0:
            del data["oracle_noise"]
        if isinstance(data, dict) and data.get("comparisons_per_policy", 0) is None:
            del data["comparisons_per_policy"]  # the same for the full tournament
        if isinstance(data, dict) and data.get("oracle_reads") == "preferences":
            del data["oracle_reads"]  # the same for the oracle of eq. 4's scores
        if isinstance(data, dict) and data.get("stop_after_passes") == 1:
            del data["stop_after_passes"]  # the same for the paper's stop rule
        if isinstance(data, dict) and data.get("stop_at_generation", 0) is None:
            del data["stop_at_generation"]  # the same for the stop rule alone
        if isinstance(data, dict) and data.get("fs_ppl_prefers") == "edge":
            del data["fs_ppl_prefers"]  # the same for the paper's eq. 8
        if isinstance(data, dict) and data.get("objectives") == ["quality"]:
            del data["objectives"]  # the same for the paper's objectives,
            data.pop("novelty", None)  # whose novelty settings are unused
        if isinstance(data, dict) and data.get("novelty") == NoveltySettings().model_dump():
            data.pop("novelty", None)
        if isinstance(data, dict) and data.get("search") in ("afpo", "cma-es", "nsga2"):
            data.pop("qd", None)  # the quality-diversity settings are unused
        if isinstance(data, dict) and data.get("search") == "nsga2":
            data.pop("cma_sigma", None)  # CMA-ES's step size is unused too
        if isinstance(data, dict) and (data.get("qd") or {}).get("reevaluated") == 0:
            del data["qd"]["reevaluated"]  # the same for the naive archive
        if isinstance(data, dict) and data.get("final_choice_starts") == 0:
            del data["final_choice_starts"]  # the same for the paper's final choice
        if isinstance(data, dict) and data.get("evaluations", 0) is None:
            del data["evaluations"]  # the same for a budget of generations alone
        if isinstance(data, dict) and data.get("min_replaced", 0) is None:
            del data["min_replaced"]
        if isinstance(data, dict) and "crowd" in data and not data["crowd"]:
            del data["crowd"]  # the same for the one surrogate
        if isinstance(data, dict) and data.get("crowd_answers", 0) is None:
            del data["crowd_answers"]
        if isinstance(data, dict) and data.get("search") == "afpo":
            del data["search"]  # the same for the paper's search, whose setting CMA-ES's
            data.pop("cma_sigma", None)  # step size is not
        return data


def trial_config(raw: dict, source: str = "trial", *, stored: bool = False) -> TrialConfig:
    """Validate a mapping into a TrialConfig, raising ConfigError listing every problem.

    ``stored``: the mapping was read from a results store or a session file, where
    a configuration without a world was written before worlds had names: it is v1's.
    """
    if stored and isinstance(raw, dict) and "world" not in raw:
        raw = {**raw, "world": LEGACY_WORLD}
    try:
        return TrialConfig.model_validate(raw)
    except ValidationError as error:
        raise ConfigError(format_validation_error(error, prefix=source)) from None


def stored_trial_config(config_json: str) -> TrialConfig:
    """The TrialConfig of a stored trial's JSON (see ``trial_config(stored=True)``)."""
    return trial_config(json.loads(config_json), source="stored trial", stored=True)
