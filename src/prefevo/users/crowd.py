"""A crowd of surrogate users answering one trial (``TrialConfig.crowd``), beyond the
paper: its last line of future work, "combining interactions from multiple users".

Each member is the paper's surrogate (section 2.2.3) with traits of its own: its rule
(eq. 5 or eq. 8), its noise, latency and fatigue, and a probability of skipping a
pair (giving no answer at all, as B-Pref's skipping teacher does). Every pair the
search asks goes to every member. Each member answers after its own latency, counted
in the user model's training iterations as a lone surrogate's is (the members think
at once, so the model trains while the slowest one it waits for considers the pair);
the pair closes once ``needed`` members have answered (the quickest; equal latencies
in an order drawn for the pair), or once every member has answered or skipped it.
Every answer that closed the pair is kept, with its member's index, and the trial
adds them all to P (:class:`prefevo.users.preferences.PreferenceMatrix`).

FS-PPL's stop (section 2.3) is the crowd's, not a member's: the members are shown the
same robots, so the crowd stops answering for good once the stop rule says so, as a
lone surrogate would.

Randomness: member i draws its noise and skip coins from its own stream, the i-th
child of the trial's user stream (so a member's answers do not depend on the crowd
around it); the order among equal latencies comes from the user stream itself. Every
coin is drawn for every pair, whatever the member's noise or skip, so that the same
seed gives the same crowd bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from prefevo.users.base import MemberAnswer, ShownPolicy, StopsPastTheBarrier
from prefevo.users.surrogate import fs_ppl_preference, ppl_preference
from prefevo.vocabulary import Rule


@dataclass(frozen=True)
class CrowdMemberTraits:
    """How one member answers (the validated ``prefevo.config.CrowdMember``, its rule
    resolved to the trial's where it named none)."""

    rule: Rule
    noise: float = 0.0
    latency: int = 100
    fatigue: float = 0.0
    skip: float = 0.0

    def __post_init__(self) -> None:
        if self.rule not in ("edge_and_end", "edge"):
            raise ValueError(f"unknown surrogate rule {self.rule!r}")
        if not 0.0 <= self.noise <= 1.0:
            raise ValueError(f"noise must be in [0, 1], got {self.noise!r}")
        if not 0.0 <= self.skip < 1.0:
            raise ValueError(f"skip must be in [0, 1), got {self.skip!r}")
        if not isinstance(self.latency, int) or self.latency < 1:
            raise ValueError(f"latency must be a positive integer, got {self.latency!r}")
        if not (self.fatigue >= 0.0 and np.isfinite(self.fatigue)):
            raise ValueError(f"fatigue must be >= 0, got {self.fatigue!r}")


@dataclass(frozen=True)
class _Arrival:
    iterations: int
    """When the member is done with the pair, in training iterations."""
    member: int
    answer: int | None
    """None: the member skips the pair."""


class CrowdAnswers:
    """The crowd's answers to one pair, arriving as the model trains (PendingAnswer)."""

    def __init__(self, arrivals: Sequence[_Arrival], needed: int | None) -> None:
        self._arrivals = list(arrivals)  # in the order they arrive
        self._needed = needed
        self._trained = 0

    def poll(self, trained: int) -> list[MemberAnswer] | None:
        self._trained += trained
        arrived = [a for a in self._arrivals if a.iterations <= self._trained]
        answers = [MemberAnswer(a.member, a.answer) for a in arrived if a.answer is not None]
        if self._needed is not None and len(answers) >= self._needed:
            return answers[: self._needed]
        if len(arrived) == len(self._arrivals):
            return answers  # every member has answered or skipped
        return None


class SurrogateCrowd(StopsPastTheBarrier):
    """Surrogate users answering one trial together; see the module docstring."""

    def __init__(
        self,
        members: Sequence[CrowdMemberTraits],
        user_seed: np.random.SeedSequence,
        needed: int | None = None,
        stop_above_y: float | None = None,
        passes_needed: int = 1,
    ) -> None:
        if not members:
            raise ValueError("a crowd needs at least one member")
        if needed is not None and not 1 <= needed <= len(members):
            raise ValueError(f"needed must be in [1, {len(members)}], got {needed!r}")
        self.members = list(members)
        self.needed = needed
        self._set_stop(stop_above_y, passes_needed)
        self.passes_in_a_row = 0
        self._rng = np.random.default_rng(user_seed)
        self._member_rngs = [
            np.random.default_rng(member_stream(user_seed, i)) for i in range(len(members))
        ]
        self._stopped = False
        self.pairs_asked = 0
        """Pairs every member was asked so far (their fatigue counts them)."""

    def request(self, first: ShownPolicy, second: ShownPolicy) -> CrowdAnswers:
        if self._stopped:
            raise RuntimeError("this crowd has stopped answering")
        arrivals = []
        for index, (traits, rng) in enumerate(zip(self.members, self._member_rngs, strict=True)):
            answer: int | None = judge(traits.rule, first, second)
            flip, skip = rng.random() < traits.noise, rng.random() < traits.skip
            if flip:
                answer = -int(answer or 0)
            iterations = int(round(traits.latency + traits.fatigue * self.pairs_asked))
            arrivals.append(_Arrival(iterations, index, None if skip else answer))
        self.pairs_asked += 1
        tie_break = self._rng.permutation(len(self.members))
        arrivals.sort(key=lambda a: (a.iterations, int(tie_break[a.member])))
        return CrowdAnswers(arrivals, self.needed)


def member_stream(user_seed: np.random.SeedSequence, member: int) -> np.random.SeedSequence:
    """Member ``member``'s stream: the user stream's child of that index (as ``spawn``
    gives it, whatever was spawned from the stream before)."""
    return np.random.SeedSequence(user_seed.entropy, spawn_key=(*user_seed.spawn_key, member))


def judge(rule: Rule, first: ShownPolicy, second: ShownPolicy) -> int:
    """The noiseless answer of eq. 5 (``edge_and_end``) or eq. 8 (``edge``)."""
    return (
        ppl_preference(first, second)
        if rule == "edge_and_end"
        else fs_ppl_preference(first, second)
    )


__all__ = ["CrowdAnswers", "CrowdMemberTraits", "SurrogateCrowd", "judge", "member_stream"]
