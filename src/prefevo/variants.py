"""The paper's three search variants as data (section 2, Fig. 2)."""

from __future__ import annotations

from dataclasses import dataclass, replace

from prefevo.vocabulary import VARIANTS, Inputs, Rule, VariantName

__all__ = [
    "FS",
    "FS_PPL",
    "PPL",
    "VARIANTS",
    "Variant",
    "VariantName",
    "trial_variant",
    "variant",
]


@dataclass(frozen=True)
class Variant:
    name: VariantName
    uses_fitness: bool
    """Whether eq. 1 enters the quality objective."""
    uses_user: bool
    """Whether a user is queried and a user model learned."""
    surrogate_rule: Rule | None
    """PPL: eq. 5 (dEdge and dEnd); FS-PPL: eq. 8 (dEdge only)."""
    model_inputs: Inputs | None
    """PPL: 12 inputs (T/2 and T); FS-PPL: 6 inputs (T/2)."""
    user_stops_past_barrier: bool
    """FS-PPL's surrogate stops once a robot gets past the barrier (section 2.3)."""


FS = Variant("fs", True, False, None, None, False)
PPL = Variant("ppl", False, True, "edge_and_end", "half_and_end", False)
FS_PPL = Variant("fs-ppl", True, True, "edge", "half", True)


def variant(name: str) -> Variant:
    for candidate in (FS, PPL, FS_PPL):
        if candidate.name == name:
            return candidate
    raise ValueError(f"unknown variant {name!r}; choose one of {', '.join(VARIANTS)}")


def trial_variant(name: str, fs_ppl_prefers: Rule = "edge") -> Variant:
    """The variant a trial runs: the paper's, or FS-PPL with a surrogate that prefers
    by eq. 5 (``fs_ppl_prefers = "edge_and_end"``, an instrument beyond the paper,
    TrialConfig.fs_ppl_prefers). Such a user judges where the robot ends as well, so
    its model reads the sensors at T as well as at T/2, as PPL's does."""
    chosen = variant(name)
    if chosen is not FS_PPL or fs_ppl_prefers == "edge":
        return chosen
    return replace(chosen, surrogate_rule=fs_ppl_prefers, model_inputs="half_and_end")
