"""Category templates: the shape the robot plans with for an object it knows only by category and
estimated size. The source is chosen once per process by the policy (``use_templates``):

- ``"family"``: the train split's typical instance of the category's family
  (``objects.family_templates.fit_template``). Every shape parameter sits at the middle of its
  train range, and what the estimated bounding box measures (a cup's radius and height, a box's
  edges, a bottle's body height under the family's shoulder and neck) is taken from the estimate.
  Nothing of the test split and nothing of a particular room's objects enters: the policy plans
  with category knowledge. The grasps, placements and pours follow from the template's shape.
- ``"catalogue"`` (the default, which the published table was measured with): the simulated
  room's own shape of the category nearest in size. In a catalogue room that is the exact
  collision pieces, interiors and grasp parameters of the instance, an upper bound on what a
  category-level model gives. The simulator registers it (``register_template_source``) when
  ``tamma_lerobot.sim`` is imported, so the code a robot runs never imports the catalogue.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

from .family_templates import fit_template
from .shapes import ObjectSpec

TEMPLATE_SOURCES = ("catalogue", "family")
_sources: dict[str, Callable[..., ObjectSpec]] = {}
_source = {"name": "catalogue"}


def register_template_source(name: str, fn: Callable[..., ObjectSpec]) -> None:
    """Make ``fn(category, size, kind)`` the template source ``name`` (one of ``TEMPLATE_SOURCES``)."""
    if name not in TEMPLATE_SOURCES:
        raise ValueError(f"template source {name!r}: use one of {TEMPLATE_SOURCES}")
    _sources[name] = fn


def use_templates(source: str) -> None:
    """Make ``source`` (``TEMPLATE_SOURCES``) the templates of this process."""
    if source not in TEMPLATE_SOURCES:
        raise ValueError(f"templates={source!r}: use one of {TEMPLATE_SOURCES}")
    _source["name"] = source


def template_source() -> str:
    return _source["name"]


@functools.lru_cache(maxsize=4096)
def _family(category: str, size_mm: tuple | None, kind: str | None, measured: tuple = ()) -> ObjectSpec:
    return fit_template(category, None if size_mm is None else tuple(s / 1000.0 for s in size_mm), kind,
                        dict(measured))


def family_template(category: str, size=None, kind: str | None = None, measured: dict | None = None) -> ObjectSpec:
    """``fit_template`` with sizes taken to the nearest 0.1 mm and measured shape parameters to 3
    decimals (the templates are cached)."""
    size_mm = None if size is None else tuple(round(float(s) * 10000.0) / 10.0 for s in size)
    shape = tuple(sorted((str(k), round(float(v), 3)) for k, v in (measured or {}).items()))
    return _family(str(category), size_mm, kind, shape)


register_template_source("family", family_template)


def category_template(category: str, size=None, kind: str | None = None, measured: dict | None = None) -> ObjectSpec:
    """The template of ``category`` for the bounding box ``size`` (m; None: the typical one) from the
    process's source (``use_templates``); ``kind`` names a toy's kind (duck, car, robot) when
    perception told it, ``measured`` the shape parameters depth measured
    (``perception.profile.measured_shape``), which the family templates take and the catalogue,
    whose shapes are fixed, does not."""
    name = _source["name"]
    fn = _sources.get(name)
    if fn is None:
        raise RuntimeError(f"policy.templates={name} is the simulated room's catalogue, and the simulator "
                           "is not loaded in this process: use --policy.templates=family (category "
                           "templates), or run in the simulator (--env.type=tamma_room)")
    if measured and name == "family":
        return fn(category, size, kind, measured)
    return fn(category, size, kind)
