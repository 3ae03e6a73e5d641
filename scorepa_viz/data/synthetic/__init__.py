"""Procedural PartNet-like furniture: chairs, tables and lamps built from trimesh primitives.

A shape is a list of parts. Repeated parts (legs, slats, spokes, ...) share ONE template mesh and
are placed with rigid transforms, so downstream code can treat them as instances of one part.

Conventions: +y is up, the floor is y = 0, +z is the front, units are roughly metres.

Two generators make them. The compositional one (`compose` and `compose_<category>`, data split v4
on) combines slots freely: a chair is any support under any seat, with any back, arms and extras.
The families (one module per category, its `FAMILIES` tuple) are the hand-written templates of
splits v1-v3, kept as they were so that earlier numbers can be reproduced.

Layout: `primitives` (transforms and template meshes), `common` (the shape records, the part
collector `_Builder`, furniture bits several builders share), the family modules, the grammar
modules. This module holds the registries and the public API.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np

from . import chair, compose_chair, compose_lamp, compose_table, lamp, table
from .common import CATEGORIES, MAX_PARTS, MIN_PARTS, Family, RawPart, RawShape, _Builder
from .compose import Grammar, Plan
from .primitives import _chance

__all__ = ["CATEGORIES", "GENERATORS", "GRAMMARS", "MAX_PARTS", "MIN_PARTS", "REGISTRY", "Family", "Grammar", "Plan",
           "RawPart", "RawShape", "choose_family", "compose_draft", "compose_raw_shape", "families", "family_weights",
           "generate_raw_shape", "grammar_tags"]

GENERATORS = ("grammar", "families")  # the compositional generator (the default), the v1-v3 families
GRAMMARS: dict[str, Grammar] = {"chair": compose_chair.GRAMMAR, "table": compose_table.GRAMMAR,
                                "lamp": compose_lamp.GRAMMAR}

# category -> family name -> Family, in a fixed order (the order random draws index into).
REGISTRY: dict[str, dict[str, Family]] = {
    "chair": {f.name: f for f in chair.FAMILIES},
    "table": {f.name: f for f in table.FAMILIES},
    "lamp": {f.name: f for f in lamp.FAMILIES},
}
assert tuple(REGISTRY) == CATEGORIES


def _registered(category: str) -> dict[str, Family]:
    if category not in REGISTRY:
        raise ValueError(f"unknown category {category!r}; expected one of {CATEGORIES}")
    return REGISTRY[category]


def families(category: str, exclude: Iterable[str] = ()) -> tuple[str, ...]:
    """Family names of a category in registry order, less those named in `exclude`.

    Raise ValueError for an unknown category or an excluded name that is not a family of it.
    """
    names = tuple(_registered(category))
    exclude = set(exclude)
    unknown = sorted(exclude - set(names))
    if unknown:
        raise ValueError(f"unknown {category} families {unknown}; expected some of {names}")
    return tuple(n for n in names if n not in exclude)


def family_weights(category: str, exclude: Iterable[str] = ()) -> dict[str, float]:
    """Family name -> probability of being drawn at random (weights normalised over the kept families)."""
    names = families(category, exclude)
    total = sum(REGISTRY[category][n].weight for n in names)
    return {n: REGISTRY[category][n].weight / total for n in names}


def choose_family(category: str, rng: np.random.Generator, exclude: Iterable[str] = ()) -> str:
    """Draw a family name of `category` with probability proportional to its weight."""
    names = families(category, exclude)
    if not names:
        raise ValueError(f"every {category} family is excluded")
    w = np.array([REGISTRY[category][n].weight for n in names])
    if np.all(w == w[0]):
        # Equal weights draw one integer, as the generator did before weights existed, so those
        # splits (and splits with the newer families excluded) are reproduced exactly.
        return names[int(rng.integers(len(names)))]
    cdf = np.cumsum(w) / w.sum()
    return names[min(int(np.searchsorted(cdf, rng.random(), side="right")), len(names) - 1)]


def generate_raw_shape(category: str, rng: np.random.Generator, family: str | None = None,
                       exclude: Iterable[str] = ()) -> RawShape:
    """One shape of `family`, or of a family drawn by weight (choose_family) that is not in `exclude`.

    Raise ValueError for an unknown category or family, or a family that is also excluded.
    """
    exclude = tuple(exclude)
    if family is None:
        family = choose_family(category, rng, exclude)
    elif family not in families(category, exclude):
        why = "is excluded" if family in exclude else f"is unknown; expected one of {families(category)}"
        raise ValueError(f"{category} family {family!r} {why}")
    # Half the shapes have softened edges (real parts are rarely sharp boxes).
    soft = rng.uniform(0.2, 0.7) if _chance(rng, 0.5) else 0.0
    return REGISTRY[category][family].build(_Builder(category, family, soft), rng)


def _grammar(category: str) -> Grammar:
    if category not in GRAMMARS:
        raise ValueError(f"unknown category {category!r}; expected one of {CATEGORIES}")
    return GRAMMARS[category]


def grammar_tags(category: str) -> tuple[str, ...]:
    """Every "slot=option" (and "extra=<name>") a compositional shape of `category` can have."""
    return _grammar(category).tags()


def compose_raw_shape(category: str, rng: np.random.Generator, held_out: Iterable[str] = (),
                      required: Iterable[str] = ()) -> RawShape:
    """One shape of the compositional generator: none of the `held_out` tags, all of the `required` ones.

    Its `family` is the plan's name ("support=legs seat=slab back=slats_v arms=none +apron").
    Raise ValueError for an unknown category or tag, or tags no plan can satisfy.
    """
    return compose_draft(category, rng, held_out, required).finish()


def compose_draft(category: str, rng: np.random.Generator, held_out: Iterable[str] = (),
                  required: Iterable[str] = ()) -> _Builder:
    """`compose_raw_shape` before its builder's `finish`: `.count` parts, `.finish()` the RawShape.

    The same draws of `rng` as compose_raw_shape, and the same shape once finished.
    """
    return _grammar(category).draft(rng, held_out, required)
