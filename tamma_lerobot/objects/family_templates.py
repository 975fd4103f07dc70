"""The shapes a robot plans with for objects it knows by category: the object families' shape
builders, and each category's typical train-split instance (``TRAIN_MEANS``), shipped as data.

``fit_template(category, size, kind)`` builds the typical instance with what an estimated bounding
box measures taken from it (``objects.categories`` serves it to the policy). ``TRAIN_MEANS`` holds
each parameter at the middle of its train band, the most likely choice and the middle mass. It is
written by ``python -m tamma_lerobot.sim.tamma_room.families --write-train-means``, from the
families the simulator draws (``tamma_lerobot/sim/tamma_room/families.py``). A test checks that the
two agree. Nothing of the test split is here, so the policy, which may import this module but never
the simulator, cannot know a test instance. The builders are the simulator's too: it builds every
family instance with ``build``.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from . import shapes
from .shapes import Geom, Interior, ObjectSpec, _circle, _cone, _rect

BOTTLE_WALL_M = 0.003  # the oracle's neck grasp adds 3 mm to the bore (skills/grasping.py)
TOY_BASE_MASS_KG = {"duck": 0.05, "car": 0.08, "robot": 0.06}  # the catalogue toys' masses (robot: ours)
TRAIN_MEANS_PATH = Path(__file__).with_name("family_train_means.json")
#: category -> the train split's typical drawn values (see the module docstring)
TRAIN_MEANS: dict[str, dict] = json.loads(TRAIN_MEANS_PATH.read_text())  # package data: always shipped


# ---- the families' shape builders ------------------------------------------------------------------
def tapered_cup(name: str, colour: str, r_rim: float, height: float, taper: float, wall: float,
                mass_kg: float, bottom: float = 0.006) -> ObjectSpec:
    """A cup whose wall widens from the base (radius ``r_rim / (1 + taper)``) to the rim (outer radii);
    straight (the catalogue's ``shapes.cup``) below 1 % taper."""
    if taper < 0.01:
        return shapes.cup(name, colour, r_rim, height, wall, bottom, mass_kg)
    r_base = r_rim / (1.0 + taper)
    geoms = [Geom("cylinder", (r_base - 0.0005, bottom / 2), (0, 0, bottom / 2))]
    geoms += _cone(r_base - wall / 2, bottom - 0.001, r_rim - wall / 2, height - 0.001, wall, 16)
    interior = Interior("revolved", ((bottom, r_base - wall), (height, r_rim - wall)))
    return ObjectSpec(name, "cup", colour, (2 * r_rim, 2 * r_rim, height), mass_kg, tuple(geoms),
                      _circle(r_rim), interior,
                      {"outer_radius": r_rim, "base_radius": r_base, "wall": wall, "bottom": bottom,
                       "height": height})


def handled_mug(name: str, colour: str, r_out: float, height: float, wall: float, reach: float,
                thickness: float, low: float, top_below_rim: float, mass_kg: float,
                half_width: float = 0.007, bottom: float = 0.008) -> ObjectSpec:
    """``shapes.mug`` with its handle's reach out of the wall, bar thickness and arm heights (lower
    arm at ``low`` of the height, upper ``top_below_rim`` under the rim) as drawn parameters."""
    return shapes.mug(name, colour, r_out, height, wall, bottom, mass_kg, handle_reach=reach,
                      handle_thickness=thickness, handle_half_width=half_width, handle_low=low,
                      handle_high=1.0 - top_below_rim / height)


def cuboid(name: str, colour: str, lx: float, ly: float, lz: float, density: float) -> ObjectSpec:
    """A block of ``lx`` x ``ly`` x ``lz`` (category cube: a cube is the case of equal sides)."""
    return ObjectSpec(name, "cube", colour, (lx, ly, lz), density * lx * ly * lz,
                      (Geom("box", (lx / 2, ly / 2, lz / 2), (0, 0, lz / 2)),), _rect(lx / 2, ly / 2), None,
                      {"edge": min(lx, ly, lz)})


def toy_robot(name: str, colour: str, mass_kg: float = 0.06) -> ObjectSpec:
    """Toy robot: two legs, a torso with arms at its sides, a head (white) and an antenna (toy)."""
    white, grey = (*shapes.COLOURS["white"], 1.0), (*shapes.COLOURS["grey"], 1.0)
    geoms = (
        Geom("box", (0.012, 0.009, 0.020), (0, 0.012, 0.020)),
        Geom("box", (0.012, 0.009, 0.020), (0, -0.012, 0.020)),
        Geom("box", (0.015, 0.022, 0.022), (0, 0, 0.062)),
        Geom("box", (0.008, 0.005, 0.020), (0, 0.027, 0.062), rgba=grey),
        Geom("box", (0.008, 0.005, 0.020), (0, -0.027, 0.062), rgba=grey),
        Geom("box", (0.013, 0.015, 0.013), (0, 0, 0.097), rgba=white),
        Geom("cylinder", (0.002, 0.006), (0, 0, 0.116), rgba=grey),
    )
    return ObjectSpec(name, "toy", colour, (0.030, 0.064, 0.122), mass_kg, geoms, _rect(0.015, 0.032),
                      params={"kind": "robot"})


def scaled(spec: ObjectSpec, s: float, mass_kg: float) -> ObjectSpec:
    """``spec`` scaled by ``s`` about its frame's origin (the bottom centre), with mass ``mass_kg``."""
    geoms = tuple(replace(g, size=tuple(v * s for v in g.size), pos=tuple(v * s for v in g.pos))
                  for g in spec.geoms)
    params = dict(spec.params)
    if "bbox_centre_x" in params:
        params["bbox_centre_x"] *= s
    return replace(spec, size=tuple(v * s for v in spec.size), mass_kg=mass_kg, geoms=geoms,
                   footprint=np.asarray(spec.footprint) * s, params=params)


# ---- building one instance from its drawn values -----------------------------------------------
TOYS: dict[str, tuple[Callable[[str, str], ObjectSpec], str]] = {
    "duck": (shapes.duck, "duck"), "car": (shapes.toy_car, "toy car"), "robot": (toy_robot, "toy robot"),
}


def build(category: str, name: str, colour: str, v: dict) -> ObjectSpec:
    """The instance of ``category`` with drawn values ``v`` (parameters, masses, choices)."""
    if category == "cup":
        return tapered_cup(name, colour, v["rim_radius_m"], v["height_m"], v["taper"], v["wall_m"],
                           v["mass_kg"])
    if category == "mug":
        return handled_mug(name, colour, v["radius_m"], v["height_m"], v["wall_m"], v["handle_reach_m"],
                           v["handle_thickness_m"], v["handle_low"], v["handle_top_below_rim_m"],
                           v["mass_kg"])
    if category == "bottle":
        neck_r = v["neck_bore_m"] / 2 + BOTTLE_WALL_M
        neck_z = v["body_height_m"] + v["shoulder_m"]
        return shapes.bottle(name, colour, v["radius_m"], v["body_height_m"], neck_r, neck_z,
                             neck_z + v["neck_length_m"], BOTTLE_WALL_M, v["mass_kg"])
    if category == "bowl":
        r = v["rim_radius_m"]
        return shapes.bowl(name, colour, v["base_fraction"] * r, r, v["height_m"], v["wall_m"], v["mass_kg"])
    if category == "plate":
        r = v["rim_radius_m"]
        return shapes.plate(name, colour, v["base_fraction"] * r, r, v["height_m"], v["mass_kg"])
    if category == "pot":
        return shapes.pot(name, colour, v["radius_m"], v["height_m"], v["wall_m"], v["mass_kg"])
    if category == "basket":
        return shapes.basket(name, colour, v["length_m"], v["width_m"], v["height_m"], v["wall_m"],
                             v["mass_kg"])
    if category == "cube":
        e = v["edge_m"]
        return cuboid(name, colour, *e, v["cube_density"])
    if category == "sponge":
        return shapes.sponge(name, colour, v["length_m"], v["width_m"], v["thickness_m"], v["mass_kg"])
    if category == "toy":
        make, noun = TOYS[v["kind"]]
        spec = scaled(make(name, colour), v["scale"], v["mass_kg"])
        return replace(spec, params={**spec.params, "noun": noun})
    raise KeyError(f"no family for category {category!r} (have {', '.join(TRAIN_MEANS)})")


# ---- templates -----------------------------------------------------------------------------------
def _fit_size(category: str, v: dict, size) -> dict:
    """``v`` with the parameters that the bounding box ``size`` (x, y, z in the object frame, m)
    measures set from it; the rest stay the train split's."""
    sx, sy, sz = (float(s) for s in size)
    v = dict(v)
    if category in ("cup", "bowl", "plate"):
        v["rim_radius_m"], v["height_m"] = max(sx, sy) / 2, sz
    elif category in ("mug", "pot"):  # x holds the handle(s): the body's diameter is y
        v["radius_m"], v["height_m"] = sy / 2, sz
        if category == "mug":  # x = the body's diameter less the 4 mm the handle sinks in, plus its reach
            v["handle_reach_m"] = float(np.clip(sx - sy + 0.004, 0.015, 0.05))
    elif category == "bottle":
        v["radius_m"] = min(sx, sy) / 2
        v["body_height_m"] = max(0.3 * sz, sz - v["shoulder_m"] - v["neck_length_m"])
    elif category == "basket":
        v["length_m"], v["width_m"], v["height_m"] = sx, sy, sz
    elif category == "cube":
        v["edge_m"], v["cuboid"] = (sx, sy, sz), True
    elif category == "sponge":
        v["length_m"], v["width_m"], v["thickness_m"] = sx, sy, sz
    elif category == "toy":  # the scale of the kind's base shape that best gives the box
        base = TOYS[v["kind"]][0]("toy", "grey").size
        v["scale"] = float(np.exp(np.mean(np.log(np.asarray((sx, sy, sz)) / np.asarray(base)))))
    return v


#: the shape parameters a template takes from a measurement besides its bounding box
#: (``perception.profile.measured_shape``: a round container's wall profile), each with the range a
#: measurement is held to: what a cup or a bowl can physically be, not any split's band
#: (a cup's taper is not among them: its wall narrows 3-8 mm over its height, the depth noise's
#: size, and on dev rooms 300-305 the fit read 0.02-0.05 for tapers of 0.09-0.11)
MEASURED: dict[str, dict[str, tuple[float, float]]] = {
    "bowl": {"base_fraction": (0.3, 0.9)},
}


def fit_template(category: str, size=None, kind: str | None = None, measured: dict | None = None) -> ObjectSpec:
    """The shape a robot plans with for an object known only by its ``category`` and its estimated
    bounding box ``size`` (m, object frame): the train split's typical instance with what the box
    measures (radius, height, edges, a bottle's body height below the train split's shoulder and
    neck) taken from ``size``, and the shape parameters ``measured`` from depth (:data:`MEASURED`:
    a bowl's base fraction) set. A toy takes the ``kind`` named (duck, car, robot) or, without one,
    the kind whose scaled shape fits the box best. Without ``size``: the typical instance."""
    if category not in TRAIN_MEANS:
        raise KeyError(f"no template for category {category!r} (have {', '.join(TRAIN_MEANS)})")
    v = {k: (tuple(x) if isinstance(x, list) else x) for k, x in TRAIN_MEANS[category].items()}
    if category == "toy":
        kinds = [kind] if kind in TOYS else list(TOYS)

        def misfit(k: str) -> float:
            if size is None:
                return 0.0 if k == v["kind"] else 1.0
            b = np.log(np.asarray(TOYS[k][0]("toy", "grey").size))
            d = np.log(np.maximum(np.asarray(size, float), 1e-3)) - b
            return float(np.sum((d - d.mean()) ** 2))  # the shape's residual once the scale is free

        v["kind"] = min(kinds, key=misfit)
        v["mass_kg"] = TOY_BASE_MASS_KG[v["kind"]]
    if size is not None:
        if len(size) != 3 or min(float(s) for s in size) <= 0:
            raise ValueError(f"size must be three positive extents (m), got {tuple(size)}")
        v = _fit_size(category, v, size)
    for name, value in (measured or {}).items():
        if name not in MEASURED.get(category, {}):
            raise ValueError(f"{category} templates take no measured {name!r} (they take "
                             f"{', '.join(MEASURED.get(category, {})) or 'none'})")
        lo, hi = MEASURED[category][name]
        v[name] = float(np.clip(float(value), lo, hi))
    spec = build(category, f"{category}_template", "grey", v)
    return replace(spec, params={**spec.params, "template": "train-family mean, size from depth"})
