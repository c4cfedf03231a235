"""The 20 BEHAVE object categories: fixed order (index = category id), symmetry, interaction.

The order is BEHAVE's own (alphabetical, shared/REFERENCE.md section B) and must never change:
category ids are stored in artifacts.

Symmetry kinds name the rotations of the canonical frame (docs/CONVENTIONS.md: Z up, front -Y)
that map the object onto itself, so a box rotation error can take the minimum over them:

- 'none'  no symmetry (chairs, backpack, suitcase, monitor, keyboard: a front and a back).
- 'z2'    180 degrees about Z (rectangular footprints: boxes, tablesmall, toolbox, plastic
          container, yoga mat rolled along X or lying flat).
- 'z4'    multiples of 90 degrees about Z (square footprints: tablesquare, stool with a square
          or round seat on four legs).
- 'zinf'  any rotation about Z (solids of revolution standing upright: trashbin).
- 'full'  any rotation (spheres: basketball, and yogaball, whose up to 6 % squash the box
          error ignores).

Where an object is more symmetric than its kind (a round tablesmall top), the kind is the
category's common case; the error is then only over-penalised, never under-penalised.

Interaction kinds say how a person typically uses the object in BEHAVE, for composing poses:

- 'sit'        sitting on it (chairblack, chairwood, stool).
- 'carry'      lifting it with two hands or by a handle, or wearing it (boxes, toolbox,
               suitcase, plasticcontainer, trashbin, backpack).
- 'push'       standing at its front, hands on the top: pushing, lifting, leaning (tables).
- 'touch'      hands on it while standing or sitting in front (monitor, keyboard).
- 'hold_ball'  a ball held between two hands (basketball, yogaball; BEHAVE's basketball is
               mostly held, bounced and thrown rather than carried like a box).
- 'mat'        standing on it when flat, holding it when rolled (yogamat).

Two more kinds are no category's own; the synthetic data composes them for any category
('nearby') or for the balls ('kick') with dataset.interactions=behave (hoi_pipeline/data/scene.py
BEHAVE_MIX), as is kneeling and lying on a flat mat (styles of 'mat'):

- 'nearby'     the object on the floor near the person, untouched.
- 'kick'       a ball on the floor touched by a foot.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Symmetry = Literal["none", "z2", "z4", "zinf", "full"]
Interaction = Literal["sit", "carry", "push", "touch", "hold_ball", "mat"]
INTERACTION_KINDS: tuple[str, ...] = Interaction.__args__ + ("nearby", "kick")
"""Interaction kinds in a fixed order (index = the interaction id stored in artifacts): the
categories' own, then the composed-only ones; new kinds are appended, never inserted."""


@dataclass(frozen=True)
class Category:
    name: str
    symmetry: Symmetry
    interaction: Interaction


CATEGORIES: tuple[Category, ...] = (
    Category("backpack", "none", "carry"),
    Category("basketball", "full", "hold_ball"),
    Category("boxlarge", "z2", "carry"),
    Category("boxlong", "z2", "carry"),
    Category("boxmedium", "z2", "carry"),
    Category("boxsmall", "z2", "carry"),
    Category("boxtiny", "z2", "carry"),
    Category("chairblack", "none", "sit"),
    Category("chairwood", "none", "sit"),
    Category("keyboard", "none", "touch"),
    Category("monitor", "none", "touch"),
    Category("plasticcontainer", "z2", "carry"),
    Category("stool", "z4", "sit"),
    Category("suitcase", "none", "carry"),
    Category("tablesmall", "z2", "push"),
    Category("tablesquare", "z4", "push"),
    Category("toolbox", "z2", "carry"),
    Category("trashbin", "zinf", "carry"),
    Category("yogaball", "full", "hold_ball"),
    Category("yogamat", "z2", "mat"),
)

CATEGORY_NAMES: tuple[str, ...] = tuple(c.name for c in CATEGORIES)

_BY_NAME = {c.name: c for c in CATEGORIES}


def category(name: str) -> Category:
    """The category called `name`; KeyError naming the known ones if there is none."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"unknown object category {name!r}; known: {', '.join(CATEGORY_NAMES)}") from None


def category_id(name: str) -> int:
    """Index of `name` in CATEGORIES (the id stored in artifacts)."""
    return CATEGORY_NAMES.index(category(name).name)
