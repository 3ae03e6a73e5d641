"""The compositional generator: furniture as a free combination of slots, each with its own parameters.

A chair is a support, a seat, a back, arms and extras; a table a top, a support and extras; a lamp
a base, a stem, a head and extras. Each slot has named options (the chair's support: legs, a
pedestal, a sled, a cantilever tube, trestle sides, X sides, a solid block), drawn independently
by weight, and every option its own continuous parameters, drawn from the ranges that real
furniture uses (each category module cites its sources). Any combination that stands up is
allowed; the few that cannot be built (arms on a round stool seat) are redrawn.

A `Plan` names the choices, so that a split can leave one option out (held out: never drawn) or
take only shapes that have it, for the leave-one-out measure of generalisation
(benchmarks/generalisation.py). The hand-written families of data splits v1-v3 stay as they were
(`synthetic.REGISTRY`, `--generator families`), so earlier numbers can be reproduced.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable, Mapping

import numpy as np

from .common import MAX_PARTS, RawShape, _Builder

MAX_TRIES = 5000  # plans drawn (microseconds each) before giving up on one with the held-out and required options


@dataclass(frozen=True)
class Plan:
    """The options chosen for one shape: `choices` (slot, option) in slot order, and the extras."""

    category: str
    choices: tuple[tuple[str, str], ...]
    extras: tuple[str, ...] = ()

    def __getitem__(self, slot: str) -> str:
        return dict(self.choices)[slot]

    def has(self, extra: str) -> bool:
        return extra in self.extras

    @property
    def tags(self) -> frozenset[str]:
        """Every "slot=option" of the plan, and "extra=<name>" for each extra."""
        return frozenset([f"{s}={o}" for s, o in self.choices] + [f"extra={e}" for e in self.extras])

    @property
    def name(self) -> str:
        """What the shape's `family` field holds: "support=legs seat=slab back=slats_v arms=none +apron"."""
        return " ".join([f"{s}={o}" for s, o in self.choices] + [f"+{e}" for e in self.extras])


@dataclass(frozen=True)
class Grammar:
    """One category's slots (slot -> {option: weight}, in build order), extras (name -> chance),
    the rule that says whether a plan can be built, and the builder."""

    category: str
    slots: Mapping[str, Mapping[str, float]]
    extras: Mapping[str, float]
    fits: Callable[[Plan], bool]
    build: Callable[[_Builder, np.random.Generator, Plan], None]

    def tags(self) -> tuple[str, ...]:
        """Every tag a plan of this grammar can have, in order."""
        return tuple([f"{s}={o}" for s, opts in self.slots.items() for o in opts]
                     + [f"extra={e}" for e in self.extras])

    def check_tags(self, tags: Iterable[str]) -> tuple[str, ...]:
        """`tags`, as a tuple; ValueError naming the unknown ones and what is known."""
        tags = tuple(tags)
        unknown = sorted(set(tags) - set(self.tags()))
        if unknown:
            raise ValueError(f"unknown {self.category} option(s) {', '.join(unknown)}; "
                             f"choose from {', '.join(self.tags())}")
        return tags

    def draw(self, rng: np.random.Generator, held_out: Iterable[str] = (), required: Iterable[str] = ()) -> Plan:
        """A random buildable plan with none of the `held_out` tags and all of the `required` ones.

        Raises ValueError when no plan can satisfy both (e.g. every option of a slot held out).
        """
        held_out, required = set(self.check_tags(held_out)), set(self.check_tags(required))
        if held_out & required:
            raise ValueError(f"options both held out and required: {', '.join(sorted(held_out & required))}")
        for _ in range(MAX_TRIES):
            choices = []
            for slot, options in self.slots.items():
                forced = [o for o in options if f"{slot}={o}" in required]
                kept = forced or [o for o in options if f"{slot}={o}" not in held_out]
                if not kept:
                    raise ValueError(f"every {self.category} {slot} option is held out")
                w = np.array([options[o] for o in kept], float)
                choices.append((slot, kept[int(rng.choice(len(kept), p=w / w.sum()))]))
            extras = tuple(e for e, p in self.extras.items()
                           if f"extra={e}" in required or (f"extra={e}" not in held_out and rng.random() < p))
            plan = Plan(self.category, tuple(choices), extras)
            if self.fits(plan):
                return plan
        raise ValueError(f"no buildable {self.category} plan holds out {sorted(held_out)} "
                         f"and has {sorted(required)}")

    def generate(self, rng: np.random.Generator, held_out: Iterable[str] = (), required: Iterable[str] = ()) -> RawShape:
        """One shape: a plan drawn with `rng`, then built with the same generator (`draft`, finished)."""
        return self.draft(rng, held_out, required).finish()

    def draft(self, rng: np.random.Generator, held_out: Iterable[str] = (), required: Iterable[str] = ()) -> _Builder:
        """One shape's builder before `finish`: its parts placed, its part count known, no edge rounded yet.

        A build that comes out over MAX_PARTS (a plank top over a double drawer cabinet, say) is
        drawn again, plan and all: a long `data generate` must not stop on one unlucky draw.
        """
        for _ in range(MAX_TRIES):
            plan = self.draw(rng, held_out, required)
            # Half the shapes have softened edges, as the families do (real parts are rarely sharp boxes).
            b = _Builder(self.category, plan.name, soft=float(rng.uniform(0.2, 0.7)) if rng.random() < 0.5 else 0.0)
            self.build(b, rng, plan)
            if b.count <= MAX_PARTS:
                return b
        raise ValueError(f"no {self.category} plan with {sorted(required)} builds within {MAX_PARTS} parts")


def budget(b: _Builder, reserved: int = 0) -> int:
    """How many more parts a slot may add, leaving `reserved` for the slots still to come."""
    return MAX_PARTS - b.count - reserved
