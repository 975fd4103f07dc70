"""Text queries over the scene's object instances, and TaMMa's four instruction forms.

``parse_query("the green mug on table_1")`` -> :class:`ObjectQuery` (colour ``green``, categories
``("mug",)``, subscene ``table_1``), with synonyms (glass/tumbler -> cup, block -> cube, dish -> plate,
bin/crate/box -> basket, pan -> pot, rubber duck -> toy (duck), "container" -> any container,
gray -> grey, violet -> purple ...). ``find_object(query, scene)`` matches it against the
instances (``semantics.SceneSemantics`` or a list of ``ObjectInstance``) and returns a
:class:`QueryResult` (instance, centre, subscene, score):

- exact matches first: the instance's category, colour (and kind, subscene) equal the query's; of
  several, one whose scores make it at least ``soft_ratio`` times likelier than the next is taken
  (a fragment or a misclassified neighbour that barely won the name), others are ambiguous;
- none exact: a soft match on the instance's scores (P(category) x P(colour)), taken only when one
  candidate is clearly best (a sponge named yellow whose top is green: its colour scores hold both);
- nothing confirmed: the same search over the scene's *tentative* instances (seen in one scan view
  only), an answer from them marked ``tentative``; they never compete with a confirmed instance;
- nothing: :class:`UnknownObjectError`, listing what the scene has; several: :class:`AmbiguousQueryError`
  listing the candidates with their subscenes and asking for a colour or a location.

A phrase may hold a spatial relation to another object (``RELATIONS``): "the cup next to the
plate", "the cube on the plate", "the cup to the left of the plate". The anchor is found first; "on"
and "in" take what stands over its footprint; "next to" the nearest match on its table when it is
clearly the nearest; left/right/in front of/behind are taken in the frame of a ``viewpoint`` (the
robot's base pose) and refused without one. A word outside the vocabulary is never skipped: a
category with no family, a colour outside the palette (``UNTELLABLE_COLOURS``) or any other word
raises :class:`VocabularyError` naming it and what the policy knows. The exception is
``UNCHECKED_WORDS`` (materials, uses: "the plastic cup"), which perception cannot check and which
are kept as ``ignored_words``.

``parse_instruction(text)`` parses "Move the [A] to the [B]", "Stack the [A] onto the [B]",
"Pour the liquid in the [A] into the [B]" and "Tidy up the table with [A]" (a few verb variants:
put/place ... in/on, stack ... on top of, pour the [A] into the [B], clean up ...) into a task dict
``{"kind": "pick_place" | "stack" | "pour" | "tidy_up", ...}`` (the task dicts of
``sim.tamma_room.oracle``, with phrases instead of object names); anything else raises
:class:`InstructionError` naming the four forms. Politeness is dropped ("Please ...", "could you
...", "..., thanks"); where a separator word occurs twice, every cut is tried and the one whose two
phrases both name objects is taken ("Move the cup next to the plate to the basket"); two such
readings are refused, never guessed. ``resolve_instruction(task, scene, viewpoint)`` resolves the
phrases to instances and refuses an object to pick up that is too large for the gripper.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from tamma_lerobot.geometry.polygons import within_rect
from tamma_lerobot.perception.segmentation.base import HOLDING_RECEPTACLES, PALETTE
from tamma_lerobot.vocabulary import CATEGORIES, CONTAINERS, RECEPTACLES, SMALL_CATEGORIES


class QueryError(ValueError):
    """A query or an instruction that cannot be answered; the message says what to change."""


class UnknownObjectError(QueryError):
    """The query names nothing that is in the scene."""

    def __init__(self, message: str, query=None, available: list[str] | None = None):
        super().__init__(message)
        self.query = query
        self.available = available or []


class AmbiguousQueryError(QueryError):
    """The query matches several instances; ``candidates`` lists them."""

    def __init__(self, message: str, query=None, candidates: list | None = None):
        super().__init__(message)
        self.query = query
        self.candidates = candidates or []


class InstructionError(QueryError):
    """Not one of TaMMa's four instruction forms."""


class VocabularyError(UnknownObjectError):
    """A phrase with a word the policy cannot ground: a category it has no family for, a colour it
    cannot tell, a relation it cannot resolve or another word. The message names the word and what
    the policy knows instead."""


COLOUR_SYNONYMS: dict[str, str] = {
    **{c: c for c in PALETTE},
    "gray": "grey",
    "silver": "grey",
    "violet": "purple",
    "lilac": "purple",
    "magenta": "pink",
    "rose": "pink",
    "crimson": "red",
    "scarlet": "red",
    "maroon": "red",
    "navy": "blue",
    "cyan": "blue",
    "turquoise": "blue",
    "teal": "blue",
    "lime": "green",
    "olive": "green",
    "gold": "yellow",
    "golden": "yellow",
    "beige": "brown",
    "tan": "brown",
    "wooden": "brown",
    "amber": "orange",
}
#: phrase -> (categories, kind); longest phrases are matched first.
CATEGORY_SYNONYMS: dict[str, tuple[tuple[str, ...], str | None]] = {
    "cup": (("cup",), None),
    "cups": (("cup",), None),
    "glass": (("cup",), None),
    "tumbler": (("cup",), None),
    "beaker": (("cup",), None),
    "teacup": (("cup",), None),
    "tea cup": (("cup",), None),
    "paper cup": (("cup",), None),
    "mug": (("mug",), None),
    "mugs": (("mug",), None),
    "coffee mug": (("mug",), None),
    "coffee cup": (("mug",), None),
    "tea mug": (("mug",), None),
    "bottle": (("bottle",), None),
    "flask": (("bottle",), None),
    "water bottle": (("bottle",), None),
    "jug": (("bottle",), None),
    "plate": (("plate",), None),
    "dish": (("plate",), None),
    "saucer": (("plate",), None),
    "platter": (("plate",), None),
    "bowl": (("bowl",), None),
    "basket": (("basket",), None),
    "bin": (("basket",), None),
    "crate": (("basket",), None),
    "hamper": (("basket",), None),
    "box": (("basket",), None),
    "tray": (("basket",), None),
    "pot": (("pot",), None),
    "saucepan": (("pot",), None),
    "pan": (("pot",), None),
    "cooking pot": (("pot",), None),
    "casserole": (("pot",), None),
    "cube": (("cube",), None),
    "cubes": (("cube",), None),
    "block": (("cube",), None),
    "blocks": (("cube",), None),
    "brick": (("cube",), None),
    "dice": (("cube",), None),
    "sponge": (("sponge",), None),
    "scrubber": (("sponge",), None),
    "scourer": (("sponge",), None),
    "toy": (("toy",), None),
    "toys": (("toy",), None),
    "duck": (("toy",), "duck"),
    "rubber duck": (("toy",), "duck"),
    "duckie": (("toy",), "duck"),
    "ducky": (("toy",), "duck"),
    "toy duck": (("toy",), "duck"),
    "car": (("toy",), "car"),
    "toy car": (("toy",), "car"),
    "vehicle": (("toy",), "car"),
    "robot": (("toy",), "robot"),
    "toy robot": (("toy",), "robot"),
    "container": (CONTAINERS, None),
    "receptacle": (RECEPTACLES, None),
    "vessel": (CONTAINERS, None),
}
_GENERIC = {"object", "objects", "thing", "things", "item", "items", "one"}
_STOP = {
    "the",
    "a",
    "an",
    "this",
    "that",
    "these",
    "those",
    "my",
    "some",
    "of",
    "with",
    "on",
    "in",
    "at",
    "from",
    "to",
    "into",
    "onto",
    "near",
    "by",
    "standing",
    "lying",
    "which",
    "is",
    "there",
    "please",
    "little",
    "small",
    "big",
    "large",
    "tiny",
    "light",
    "dark",
    "bright",
    "empty",
    "full",
    "it",
    "top",
    "coloured",
    "colored",
    "and",
    "its",
    "liquid",
    "water",
}
_SUBSCENE_RE = re.compile(
    r"\b(?:(?:on|at|from|in|of|by|near)\s+)?(?:the\s+)?"
    r"(table[\s_-]?(?:\d+|[a-z])\b|shelf|sink|counter)\b",
    re.I,
)


#: Colour words outside the palette: the policy names each colour it sees by the nearest of
#: ``PALETTE``, so a query with one of these cannot be grounded; it is refused, never approximated.
UNTELLABLE_COLOURS = frozenset({
    "fuchsia", "indigo", "ivory", "khaki", "coral", "mauve", "ochre", "burgundy", "lavender", "peach",
    "salmon", "aqua", "mint", "cream", "bronze", "copper", "chartreuse", "tangerine", "cerulean",
    "vermilion", "auburn", "emerald", "sapphire", "ruby", "charcoal", "taupe", "mustard", "plum",
})
#: Words about what an object is made of or used for. Perception cannot check them (a depth camera
#: does not see plastic), and they never tell two objects of one category apart in a task, so a
#: phrase keeps them as ``ignored_words``: with two cups, "the plastic cup" is still ambiguous.
UNCHECKED_WORDS = frozenset({
    "cleaning", "kitchen", "drinking", "plastic", "ceramic", "porcelain", "metal", "metallic", "steel",
    "rubber", "washing", "dish", "dirty", "clean", "used", "new", "old",
})
#: How much wider than the object the fused footprint of a scanned instance may come out (m), for
#: ``too_large_to_grasp``. Measured: the narrowest side came out at most 0.3 cm wider than the truth
#: on 45 instances of three clean scans (three_tables seeds 0, 3, 7, 10 views per table at 320x240),
#: and at most 0.6 cm on 30 instances under the D435 noise model with completion (seeds 100 and
#: 104, 12 views at 320x240); 2 cm is three times that.
FOOTPRINT_SLACK_M = 0.02
#: Spatial relations inside an object phrase ("the cup next to the plate"), longest phrase first;
#: each maps to how :func:`find_object` resolves it against the scene.
RELATIONS: dict[str, str] = {
    "to the left of": "left_of", "on the left of": "left_of", "left of": "left_of",
    "to the right of": "right_of", "on the right of": "right_of", "right of": "right_of",
    "in front of": "in_front_of", "behind": "behind",
    "next to": "next_to", "close to": "next_to", "beside": "next_to", "near": "next_to", "by": "next_to",
    "on top of": "on", "on": "on", "inside of": "in", "inside": "in", "in": "in",
}
_RELATION_RE = re.compile(r"\b(" + "|".join(sorted(RELATIONS, key=len, reverse=True)).replace(" ", r"\s+")
                          + r")\s+(?=\S)")
#: Relations that depend on where the viewer stands: resolved in the frame of ``viewpoint`` (the
#: robot's base pose when it got the instruction), refused without one.
VIEW_RELATIONS = ("left_of", "right_of", "in_front_of", "behind")


@dataclass(frozen=True)
class ObjectQuery:
    """A parsed object phrase: ``colour`` (a :data:`PALETTE` name or None), ``categories`` (allowed
    categories, empty = any), ``kind`` (``duck``/``car`` or None), ``subscene`` (or None) and the words
    that were not understood."""

    text: str
    colour: str | None = None
    categories: tuple[str, ...] = ()
    kind: str | None = None
    subscene: str | None = None
    unknown_words: tuple[str, ...] = ()
    relation: str | None = None  # a RELATIONS value: the object stands so to ``anchor``
    anchor: ObjectQuery | None = None
    ignored_words: tuple[str, ...] = ()  # UNCHECKED_WORDS that the phrase held

    def describe(self) -> str:
        noun = self.kind or (
            "/".join(self.categories)
            if self.categories and len(self.categories) <= 2
            else ("container" if self.categories else "object")
        )
        where = f" on {self.subscene}" if self.subscene else ""
        rel = f" {self.relation.replace('_', ' ')} the {self.anchor.describe()}" if self.anchor else ""
        return f"{self.colour + ' ' if self.colour else ''}{noun}{rel}{where}"

    def problem(self) -> str | None:
        """Why this phrase cannot be grounded (one sentence), or None: a word outside the
        vocabulary, a colour outside the palette, no object named, or the same for the anchor."""
        cats = ", ".join(CATEGORIES)
        for w in self.unknown_words:
            if w in UNTELLABLE_COLOURS:
                return (f"cannot tell the colour {w!r} in {self.text!r}: it names colours as "
                        f"{', '.join(PALETTE)}")
        if self.unknown_words and not self.categories:
            return (f"knows no object called {' '.join(self.unknown_words)!r} ({self.text!r}): "
                    f"it handles {cats}")
        if self.unknown_words:
            return (f"does not understand {' '.join(self.unknown_words)!r} in {self.text!r}: name an "
                    f"object by its colour, its category ({cats}) and its place (on table_1, next to the "
                    f"plate)")
        if not self.categories and not self.colour and self.anchor is None and self.subscene is None:
            return f"{self.text!r} names no object: say its colour and what it is (e.g. 'the red cube')"
        return self.anchor.problem() if self.anchor is not None else None


@dataclass
class QueryResult:
    """The instance a query names, its map ``centre``, its ``subscene``, a ``score`` in [0, 1]
    (P(category) x P(colour) from the instance's scores) and whether the match was ``exact``."""

    instance: object
    centre: np.ndarray
    subscene: str | None
    score: float
    exact: bool = True
    query: ObjectQuery | None = None
    tentative: bool = False  # the instance was seen in too few views to be confirmed (see find_object)


def _canon_subscene(raw: str, known: list[str] | None) -> str:
    s = re.sub(r"[\s-]+", "_", raw.strip().lower())
    if s.startswith("table") and not s.startswith("table_"):
        s = "table_" + s[5:].lstrip("_")
    if s == "counter":
        s = "sink"
    if known:
        for k in known:
            if k.lower() == s:
                return k
    return s


def parse_query(text: str, subscenes: list[str] | None = None) -> ObjectQuery:
    """Parse an object phrase (see the module docstring). ``subscenes``: known names, to canonicalise
    "table 1" -> "table_1"."""
    raw = str(text).strip()
    s = raw.lower().strip(" .!?\"'")
    subscene = None
    m = _SUBSCENE_RE.search(s)
    if m:
        subscene = _canon_subscene(m.group(1), subscenes)
        s = (s[: m.start()] + " " + s[m.end() :]).strip()
    relation, anchor = None, None
    for m in _RELATION_RE.finditer(s):  # the first relation with an object before it
        head = s[: m.start()].strip()
        if not head or not re.search(r"[a-z]", re.sub(r"\b(?:the|a|an)\b", "", head)):
            continue
        relation = RELATIONS[re.sub(r"\s+", " ", m.group(1))]
        anchor = parse_query(s[m.end():], subscenes)
        s = head
        break
    words = re.findall(r"[a-z]+", s)
    colour = None
    cats: tuple[str, ...] = ()
    kind = None
    used = [False] * len(words)
    # category phrases, longest first
    for n in (2, 1):
        for i in range(len(words) - n + 1):
            if any(used[i : i + n]):
                continue
            ph = " ".join(words[i : i + n])
            if ph in CATEGORY_SYNONYMS:
                c, k = CATEGORY_SYNONYMS[ph]
                if cats and set(c) != set(cats) and not (k and set(c) <= set(cats)):
                    continue  # a second object in one phrase ("plate to the basket"): not understood
                if not cats or (k and not kind):  # "toy duck": keep the more specific one
                    cats, kind = c, (k or kind)
                for j in range(i, i + n):
                    used[j] = True
    for i, w in enumerate(words):
        if used[i]:
            continue
        if w in COLOUR_SYNONYMS:
            colour = COLOUR_SYNONYMS[w]
            used[i] = True
        elif w in _GENERIC or w in _STOP or w.endswith("ish") and w[:-3] in COLOUR_SYNONYMS:
            if w.endswith("ish") and w[:-3] in COLOUR_SYNONYMS:
                colour = COLOUR_SYNONYMS[w[:-3]]
            used[i] = True
    ignored = tuple(w for w, u in zip(words, used, strict=True) if not u and w in UNCHECKED_WORDS)
    unknown = tuple(w for w, u in zip(words, used, strict=True) if not u and w not in UNCHECKED_WORDS)
    return ObjectQuery(raw, colour, cats, kind, subscene, unknown, relation, anchor, ignored)


def _instances(scene) -> list:
    return list(getattr(scene, "instances", scene))


def _tentative(scene) -> list:
    """The scene's one-view instances (none for a plain list of instances)."""
    return list(getattr(scene, "tentative", None) or [])


def _label(inst) -> str:
    return inst.label() if hasattr(inst, "label") else str(inst)


#: Category pairs a shape classifier confuses; a query for one falls back to the other when the colour
#: leaves a single candidate (``find_object``).
CONFUSABLE: tuple[tuple[str, ...], ...] = (("cup", "mug"), ("basket", "pot"))
#: an instance named one of a confusable pair whose category score for the other is at least this
#: may well be the other: on dev rooms 300-339 no cup named a cup scored "mug" above 0.04, while 15
#: of the 19 mugs named cups (their handle unseen) scored 0.044-0.47
SIBLING_EVIDENCE = 0.05


def find_object(
    query: str | ObjectQuery, scene, soft_min: float = 0.08, soft_ratio: float = 3.0, viewpoint=None
) -> QueryResult:
    """The instance ``query`` names (module docstring). ``soft_min``: the least soft score taken when
    nothing matches exactly; ``soft_ratio``: how much better than the next it must be. When nothing
    confirmed matches, the scene's ``tentative`` instances (seen in one view only: an object the
    others' views did not show) are searched the same way; an answer from them says
    ``tentative=True``, and the error of the confirmed search stands when they hold no answer."""
    insts = _instances(scene)
    tentative = _tentative(scene)
    subs = sorted({str(i.subscene) for i in insts + tentative if i.subscene}
                  | set(getattr(scene, "subscenes", None) or ()))
    q = query if isinstance(query, ObjectQuery) else parse_query(query, subs)
    have = ", ".join(sorted(_label(i) for i in insts)) or "nothing (scan the subscenes first)"
    if (why := q.problem()) is not None and (q.unknown_words or (q.anchor and q.anchor.problem())):
        raise VocabularyError(f"the policy {why}", q, [_label(i) for i in insts])
    if q.relation is not None:
        return _find_related(q, scene, insts, tentative, have, soft_min, soft_ratio, viewpoint)
    if not q.categories and not q.colour:
        if q.subscene is None:
            raise AmbiguousQueryError(
                f"{q.text!r} names no object: say its colour and what it is "
                f"(e.g. 'the red cube'); the scene has: {have}",
                q,
                insts,
            )
    if q.subscene is not None and q.subscene not in subs:
        raise UnknownObjectError(
            f"there is no subscene {q.subscene!r} (query {q.text!r}): the scene has "
            f"{', '.join(subs) or 'none'}",
            q,
            [_label(i) for i in insts],
        )
    try:
        return _match(q, insts, have, soft_min, soft_ratio)
    except UnknownObjectError:
        try:
            res = _match(q, tentative, have, soft_min, soft_ratio) if tentative else None
        except QueryError:
            res = None
        if res is None:
            raise  # the confirmed search's answer: what the scene has
        res.tentative = True
        return res


def _xy(i) -> np.ndarray:
    return np.asarray(i.centre, float)[:2]


def _gap_m(a, b) -> float:
    """The horizontal gap (m) between two instances' footprints, as circles of their footprint
    half-diagonals: 0 when they touch or overlap."""
    ra = 0.5 * float(np.hypot(*np.asarray(a.extent, float)[:2]))
    rb = 0.5 * float(np.hypot(*np.asarray(b.extent, float)[:2]))
    return max(0.0, float(np.linalg.norm(_xy(a) - _xy(b))) - ra - rb)


def _on_or_in(i, anchor) -> bool:
    """Whether ``i`` stands on or in ``anchor``: its centre over the anchor's footprint and its centre
    above the anchor's support."""
    base = anchor.support_height if anchor.support_height is not None else anchor.centre[2] - anchor.extent[2] / 2
    return within_rect(i.centre, anchor.centre, anchor.extent, anchor.yaw) and float(i.centre[2]) > float(base)


def _find_related(q: ObjectQuery, scene, insts, tentative, have, soft_min, soft_ratio, viewpoint):
    """``q`` with a relation: the anchor is found first (its own errors stand, prefixed), then the
    head is matched among the instances that stand so to it.

    - ``on`` / ``in``: over the anchor's footprint and above its support;
    - ``next_to``: on the anchor's table, the nearest of the matches if its gap to the anchor is at
      most half the next one's, otherwise ambiguous (the candidates listed);
    - ``left_of`` / ``right_of`` / ``in_front_of`` / ``behind``: in the frame of ``viewpoint``
      ((x, y, yaw) of the viewer in the map: the robot's base pose), the matches on the anchor's table
      whose offset from it points mostly that way, the nearest as for ``next_to``; refused without a
      viewpoint."""
    assert q.anchor is not None and q.relation is not None
    rel_words = q.relation.replace("_", " ")
    try:
        anchor = find_object(q.anchor, scene, soft_min, soft_ratio, viewpoint)
    except AmbiguousQueryError as err:
        raise AmbiguousQueryError(f"{rel_words} which one? {err}", q, err.candidates) from err
    except UnknownObjectError as err:
        raise type(err)(f"{rel_words} what? {err}", q, err.available) from err
    if q.relation in VIEW_RELATIONS and viewpoint is None:
        raise VocabularyError(
            f"{q.text!r}: '{rel_words}' depends on where one stands and the robot has no viewpoint here; "
            f"name the object by its colour or say 'next to'", q, [_label(i) for i in insts])
    head = ObjectQuery(q.text, q.colour, q.categories, q.kind, q.subscene or anchor.subscene, (),
                       ignored_words=q.ignored_words)
    a = anchor.instance
    what = ObjectQuery(q.text, q.colour, q.categories, q.kind).describe()  # the head, without a table
    where = f"the {getattr(a, 'description', _label(a))}"
    pool = [i for i in insts + tentative if i is not a]
    if q.relation in ("on", "in"):
        near = [i for i in pool if _on_or_in(i, a)]
        try:
            return _match(head, near, have, soft_min, soft_ratio)
        except UnknownObjectError:
            raise UnknownObjectError(f"nothing {rel_words} {where} is a {what} (query {q.text!r}); "
                                     f"{where} is on {a.subscene}", q, [_label(i) for i in near]) from None
    cands = [i for i in pool if _head_matches(head, i) and i.subscene == a.subscene]
    if q.relation in VIEW_RELATIONS:
        x, y, yaw = (float(v) for v in viewpoint)
        fwd = np.array([np.cos(yaw), np.sin(yaw)])
        left = np.array([-fwd[1], fwd[0]])
        axis = {"left_of": left, "right_of": -left, "in_front_of": -fwd, "behind": fwd}[q.relation]
        side = [i for i in cands
                if (d := _xy(i) - _xy(a)) @ axis > abs(d @ np.array([-axis[1], axis[0]]))]
        cands = side
    if not cands:
        raise UnknownObjectError(f"no {what} is {rel_words} {where} on {a.subscene} (query {q.text!r})",
                                 q, [_label(i) for i in insts])
    cands.sort(key=lambda i: _gap_m(i, a))
    if len(cands) > 1 and _gap_m(cands[0], a) >= 0.5 * _gap_m(cands[1], a):
        _raise_ambiguous(q, cands[:3])
    i = cands[0]
    return QueryResult(i, np.asarray(i.centre, float), i.subscene, 1.0, True, q,
                       tentative=any(i is t for t in tentative))


def _head_matches(q: ObjectQuery, i) -> bool:
    """``i`` is what ``q`` names (category, kind, colour, subscene), exactly."""
    if q.categories and i.category not in q.categories:
        return False
    if q.kind and getattr(i, "kind", None) and i.kind != q.kind:
        return False
    if q.colour and i.colour != q.colour:
        return False
    return not (q.subscene and i.subscene != q.subscene)


def _category_score(q: ObjectQuery, i, categories=None) -> float:
    """``i``'s category score summed over ``categories`` (default: those ``q`` names)."""
    cat = (getattr(i, "scores", {}) or {}).get("category", {})
    return float(sum(cat.get(c, 0.0) for c in (q.categories if categories is None else categories)))


def _sibling_score(q: ObjectQuery, i) -> float:
    """``i``'s category score for the confusable sibling of what ``q`` names (a mug's for "cup"), 0
    when ``q`` names no confusable category."""
    group = next((g for g in CONFUSABLE if q.categories and set(q.categories) <= set(g)), None)
    return 0.0 if group is None else _category_score(q, i, [c for c in group if c not in q.categories])


def _match(q: ObjectQuery, insts: list, have: str, soft_min: float, soft_ratio: float) -> QueryResult:
    """The one of ``insts`` that ``q`` names: exact, then soft, then a confusable category."""

    def exact_ok(i, use_sub=True) -> bool:
        return _head_matches(q if use_sub else ObjectQuery(q.text, q.colour, q.categories, q.kind), i)

    def soft(i, use_sub=True) -> float:
        sc = getattr(i, "scores", {}) or {}
        pc = sum(sc.get("category", {}).get(c, 0.0) for c in q.categories) if q.categories else 1.0
        if q.kind and getattr(i, "kind", None) and i.kind != q.kind:
            pc *= 0.05
        pk = sc.get("colour", {}).get(q.colour, 0.0) if q.colour else 1.0
        if use_sub and q.subscene and i.subscene != q.subscene:
            return 0.0
        return float(pc * pk)

    exact = [i for i in insts if exact_ok(i)]
    if len(exact) == 1:
        i = exact[0]
        return QueryResult(i, np.asarray(i.centre, float), i.subscene, max(soft(i), 1e-3), True, q)
    if len(exact) > 1:
        # several instances carry the name; one far likelier than the rest (its category and colour
        # scores, the same ``soft_ratio`` as below) is the one meant: a fragment or a misclassified
        # neighbour that barely won its name does not make a well-seen object ambiguous. Two that the
        # scores cannot tell apart stay ambiguous.
        ranked = sorted(((soft(i), k) for k, i in enumerate(exact)), reverse=True)
        if ranked[0][0] > 0 and ranked[0][0] >= soft_ratio * ranked[1][0]:
            i = exact[ranked[0][1]]
            return QueryResult(i, np.asarray(i.centre, float), i.subscene, ranked[0][0], True, q)
        # a "cup" beside a mug named a cup: the one that does not look like its sibling is the cup
        looks_other = [i for i in exact if _sibling_score(q, i) >= SIBLING_EVIDENCE]
        rest = [i for i in exact if i not in looks_other]
        if looks_other and len(rest) == 1:
            i = rest[0]
            return QueryResult(i, np.asarray(i.centre, float), i.subscene, max(soft(i), 1e-3), True, q)
        _raise_ambiguous(q, exact)
    scored = sorted(((soft(i), k) for k, i in enumerate(insts)), reverse=True)
    scored = [(s, k) for s, k in scored if s >= soft_min]
    if scored and (len(scored) == 1 or scored[0][0] >= soft_ratio * scored[1][0]):
        i = insts[scored[0][1]]
        return QueryResult(i, np.asarray(i.centre, float), i.subscene, scored[0][0], False, q)
    if len(scored) > 1:
        _raise_ambiguous(q, [insts[k] for _, k in scored if _ >= scored[0][0] / soft_ratio])
    # categories a shape classifier confuses (a mug with its handle hidden is a cup; a basket seen in
    # part looks like a pot): the one object of the named colour in the sibling category
    group = next((g for g in CONFUSABLE if q.categories and set(q.categories) <= set(g)), None)
    if group is not None and q.colour:
        near = [i for i in insts if i.category in group and i.colour == q.colour
                and not (q.subscene and i.subscene != q.subscene)]
        # several: the one whose scores say it may be what was asked (a mug among cups)
        likely = near if len(near) == 1 else [i for i in near if _category_score(q, i) >= SIBLING_EVIDENCE]
        if len(likely) == 1:
            i = likely[0]
            return QueryResult(i, np.asarray(i.centre, float), i.subscene, max(soft(i), 1e-3), False, q)
    if q.subscene:
        elsewhere = [i for i in insts if exact_ok(i, use_sub=False)]
        if elsewhere:
            raise UnknownObjectError(
                f"no {q.describe()} (query {q.text!r}); "
                f"{'there is' if len(elsewhere) == 1 else 'there are'} "
                f"{', '.join(_label(i) for i in elsewhere)}",
                q,
                [_label(i) for i in insts],
            )
    raise UnknownObjectError(
        f"nothing in the scene is {'an' if q.describe()[:1].lower() in 'aeiou' else 'a'} {q.describe()} "
        f"(query {q.text!r}); the scene has: {have}",
        q,
        [_label(i) for i in insts],
    )


def _raise_ambiguous(q: ObjectQuery, cands: list) -> None:
    listing = ", ".join(f"{_label(i)} (id {i.id})" for i in cands)
    hint = "its colour" if not q.colour else "its table"
    if not q.colour and q.subscene is None:
        hint = "its colour or its table"
    ex = cands[0]
    raise AmbiguousQueryError(
        f"{q.text!r} matches {len(cands)} objects: {listing}; say which by {hint} (e.g. '{ex.label()}')"
        if hasattr(ex, "label")
        else f"{q.text!r} matches {len(cands)} objects: {listing}; say which by {hint}",
        q,
        cands,
    )


# ---- instructions --------------------------------------------------------------------------------

INSTRUCTION_FORMS = (
    "Move the [A] to the [B]",
    "Stack the [A] onto the [B]",
    "Pour the liquid in the [A] into the [B]",
    "Tidy up the table with [A]",
    "Discard the [A] (into the [B])",
)
#: (kind, verb prefix, separator between the two phrases, whether the second phrase may be left out).
#: The phrases are found by trying every place the separator occurs (``_splits``), so "Move the cup
#: next to the plate to the basket" splits at the second "to" (the first leaves "cup next").
_FORMS: list[tuple[str, re.Pattern, re.Pattern, bool]] = [
    ("pour", re.compile(r"^pour\s+(?:out\s+)?(?:the\s+)?(?:liquid|water|contents?|drink|juice)\s+"
                        r"(?:in|from|of|inside)\s+"), re.compile(r"\s+(?:into|in|to|onto|over)\s+"), False),
    ("pour", re.compile(r"^pour\s+(?:from\s+)?"), re.compile(r"\s+(?:into|in|to)\s+"), False),
    ("stack", re.compile(r"^(?:stack|pile)\s+"), re.compile(r"\s+(?:onto|on\s+top\s+of|on|upon|over)\s+"),
     False),
    ("pick_place", re.compile(r"^(?:move|bring|carry|take|transfer)\s+"),
     re.compile(r"\s+(?:to|into|onto|inside)\s+"), False),
    ("pick_place", re.compile(r"^(?:put|place|drop|set)\s+"),
     re.compile(r"\s+(?:into|in|inside|onto|on|to)\s+"), False),
    # "discard the A" (into the B; by default into the basket: the robot's bin)
    ("pick_place", re.compile(r"^(?:discard|throw\s+away|throw\s+out|dispose\s+of|bin)\s+"),
     re.compile(r"\s+(?:into|in|inside|to)\s+"), True),
    ("tidy_up", re.compile(r"^(?:tidy|clean|clear)(?:\s+up)?\s+"), re.compile(r"\s+(?:with|using|into|in)\s+"),
     False),
]
#: Politeness and address around an instruction, dropped before parsing.
_POLITE_HEAD = re.compile(r"^(?:(?:please|kindly|robot|hey|ok|okay|now|could\s+you|can\s+you|would\s+you|"
                          r"will\s+you|i\s+want\s+you\s+to|i'?d\s+like\s+you\s+to|go\s+and|go\s+ahead\s+and)"
                          r"[\s,]+)+")
_POLITE_TAIL = re.compile(r"(?:[\s,]+(?:please|thanks|thank\s+you|for\s+me|now))+$")
#: "Bring me the cup", "give the cup to me": the destination is the speaker, whose place the
#: robot does not know.
_TO_SPEAKER = re.compile(r"^(?:bring|give|hand|fetch|get|pass)\s+(?:me|us)\b|\b(?:to|for)\s+(?:me|us)$")
_TABLE_WORDS = ("table", "tables", "desk", "")


def _polite_strip(low: str) -> str:
    prev = None
    while prev != low:
        prev = low
        low = _POLITE_TAIL.sub("", _POLITE_HEAD.sub("", low)).strip(" ,")
    return low


def _splits(rest: str, sep: re.Pattern, optional: bool) -> list[tuple[str, str | None]]:
    """Every (first phrase, second phrase) that ``sep`` can cut ``rest`` into (and ``(rest, None)``
    when the second phrase is optional)."""
    out = [(rest[: m.start()], rest[m.end():]) for i in range(len(rest))
           if (m := sep.match(rest, i)) and m.start() > 0 and m.end() < len(rest)]
    if optional:
        out.append((rest, None))
    return out


def _tidy_task(t: str, a: str) -> dict | None:
    """The tidy-up dict for table phrase ``t`` and receptacle phrase ``a`` (see ``parse_instruction``),
    None when ``t`` is not a table."""
    tm = _SUBSCENE_RE.fullmatch(t) if t not in _TABLE_WORDS else None
    if t not in _TABLE_WORDS and tm is None:
        return None  # "tidy up the room with ..." is not a table
    table = _canon_subscene(tm.group(1), None) if tm else None
    q = parse_query(a)
    if q.categories and set(q.categories) <= set(RECEPTACLES) and q.categories[0] in HOLDING_RECEPTACLES:
        return {"kind": "tidy_up", "table": table, "into": a}
    return {"kind": "tidy_up", "table": table, "table_of": a, "into": "basket"}


def _phrase_problems(task: dict) -> list[str]:
    """Why the phrases of a one-step task cannot be grounded (empty: they can)."""
    keys = ("into", "table_of") if task["kind"] == "tidy_up" else ("object", "target")
    return [p for k in keys if task.get(k) and (p := parse_query(task[k]).problem())]


# clauses of a long instruction: ", ", ", and ", ", then ", "; ", " and then ", " then "
_CLAUSE_SPLIT = re.compile(r"\s*(?:,\s*(?:and\s+)?(?:then\s+)?|;\s*|\s+and\s+then\s+|\s+then\s+)")


def _clean_phrase(p: str) -> str:
    p = re.sub(r"\s+", " ", p.strip(" .,!?\"'"))
    return re.sub(r"^(?:the|a|an)\s+", "", p, flags=re.I)


def parse_instruction(text: str) -> dict:
    """A task dict from one of TaMMa's four instruction forms:

    - ``{"kind": "pick_place", "object": A, "target": B}`` (Move the A to the B)
    - ``{"kind": "stack", "object": A, "target": B}`` (Stack the A onto the B)
    - ``{"kind": "pour", "object": A, "target": B}`` (Pour the liquid in the A into the B)
    - ``{"kind": "tidy_up", "table": T or None, "into": A}`` (Tidy up the table with A) when A is a
      receptacle (basket, bowl, pot ...); otherwise A marks the table: ``{"kind": "tidy_up",
      "table": None, "table_of": A, "into": "basket"}``. ``T`` is a named subscene ("Tidy up
      table_1 with the basket").

    The phrases are kept as text (articles dropped); ``resolve_instruction`` maps them to instances.
    - ``{"kind": "pick_place", "object": A, "target": B or "basket"}`` (Discard the A (into the B))
    - ``{"kind": "long", "steps": [...]}``: several clauses joined by ", ", ", and ", "; " or "then",
      each in one of the forms ("Pour the water from the bottle into the pot, discard the bottle,
      and place the sponge in the pot").

    Politeness and address ("please", "could you", "robot,", "..., thanks") are dropped. Where a
    separator word occurs more than once ("Move the cup next to the plate to the basket"), every cut
    is tried and the one whose two phrases both name objects is taken; two such cuts are refused
    as ambiguous, never guessed.

    Raises :class:`InstructionError` (one line, naming the forms) for anything else, and for an
    instruction whose destination is the speaker ("Bring me the red cup"); :class:`VocabularyError`
    when the form is right but a phrase holds a word the policy cannot ground."""
    s = re.sub(r"\s+", " ", str(text).strip().rstrip(".!?")).strip()
    low = _polite_strip(s.lower())
    clauses = [c for c in _CLAUSE_SPLIT.split(low) if c.strip()]
    if len(clauses) > 1:  # a long task: one clause per step, each in one of the forms
        return {"kind": "long", "steps": [parse_instruction(c) for c in clauses]}
    if _TO_SPEAKER.search(low):
        raise InstructionError(f"{text!r} has no destination the robot knows (it does not know where you "
                               "are): say where to put it, e.g. 'Bring the red cup to the white plate'")
    good: list[dict] = []
    bad: list[str] = []
    for kind, verb, sep, optional in _FORMS:
        v = verb.match(low)
        if not v:
            continue
        for a_raw, b_raw in _splits(low[v.end():], sep, optional):
            a = _clean_phrase(a_raw)
            if kind == "tidy_up":
                b = _clean_phrase(b_raw or "")
                task = _tidy_task(a, b) if b else None
            else:
                b = _clean_phrase(b_raw) if b_raw is not None else "basket"
                task = {"kind": kind, "object": a, "target": b} if a and b else None
            if task is None:
                continue
            problems = _phrase_problems(task)
            if problems:
                bad.extend(problems)
            elif task not in good:
                good.append(task)
        if good:
            break  # the first form that reads the sentence
    if len(good) == 1:
        return good[0]
    if len(good) > 1:
        readings = "; or ".join(
            f"{t.get('object', t.get('into'))!r} to {t.get('target', t.get('table'))!r}" for t in good[:3])
        raise InstructionError(f"{text!r} can be read {len(good)} ways: {readings}; rephrase it so that "
                               "one object and one destination remain")
    if bad:
        raise VocabularyError(f"cannot do {text!r}: the policy {bad[0]}")
    raise InstructionError(
        f"cannot parse {text!r}: use one of " + "; ".join(f"'{f}'" for f in INSTRUCTION_FORMS)
    )


def too_large_to_grasp(inst) -> str | None:
    """Why the gripper cannot take ``inst`` (one sentence), or None. The instance's estimated extent
    is shrunk by the fusion's footprint over-estimate (``FOOTPRINT_SLACK_M``) first, so noise alone
    never refuses a task: only an object that no grasp primitive of its category fits even then."""
    from tamma_lerobot.planning.grasps import GRASPS, MAX_WIDTH_M, grasps

    if inst.category not in GRASPS:
        return f"the {_label(inst)} is a {inst.category}, which the robot never picks up"
    ext = np.asarray(inst.extent, float)
    size = (max(ext[0] - FOOTPRINT_SLACK_M, 0.005), max(ext[1] - FOOTPRINT_SLACK_M, 0.005), max(ext[2], 0.005))
    if grasps(inst.category, size):
        return None
    return (f"the {_label(inst)} ({100 * min(ext[:2]):.0f} cm across) is too large for the gripper, which "
            f"opens {100 * MAX_WIDTH_M:.0f} cm")


def resolve_instruction(task: dict | str, scene, viewpoint=None) -> dict:
    """``task`` (a dict from :func:`parse_instruction`, or the instruction text) with its phrases
    resolved: ``object`` / ``target`` / ``into`` become :class:`QueryResult`; a tidy-up gets its
    ``table`` (named, or the subscene of ``table_of``, or the one table that holds small objects and
    not the receptacle) and ``objects`` (the cubes, sponges and toys on it, the scene's tentative ones
    among them: a tidy-up clears what was seen once too). ``viewpoint``: (x, y, yaw) of the robot's
    base in the map, for "left of" and the like (``find_object``).

    An object to pick up that the gripper cannot take (``too_large_to_grasp``) raises
    :class:`QueryError` naming it and its size."""
    if isinstance(task, str):
        task = parse_instruction(task)
    out = dict(task)
    if task["kind"] == "long":
        out["steps"] = [resolve_instruction(st, scene, viewpoint) for st in task["steps"]]
        return out
    insts = _instances(scene)
    if task["kind"] in ("pick_place", "stack", "pour"):
        out["object"] = find_object(task["object"], scene, viewpoint=viewpoint)
        out["target"] = find_object(task["target"], scene, viewpoint=viewpoint)
        if out["object"].instance is out["target"].instance:
            raise QueryError(
                f"{task['object']!r} and {task['target']!r} are the same object "
                f"({_label(out['object'].instance)}): name two different ones"
            )
        if (why := too_large_to_grasp(out["object"].instance)) is not None:
            raise QueryError(f"cannot do {task['object']!r}: {why}")
        return out
    into = find_object(task["into"], scene, viewpoint=viewpoint)
    out["into"] = into
    small = SMALL_CATEGORIES
    table = task.get("table")
    if table is None and task.get("table_of"):
        table = find_object(task["table_of"], scene, viewpoint=viewpoint).subscene
    if table is None:
        tables = sorted(
            {
                i.subscene
                for i in insts
                if i.category in small and i.subscene != into.subscene and i.subscene not in (None, "room")
            }
        )
        if len(tables) != 1:
            raise AmbiguousQueryError(
                f"which table? small objects lie on {', '.join(tables) or 'no table'}: "
                f"say 'Tidy up table_N with the {task['into']}'",
                None,
                tables,
            )
        table = tables[0]
    out["table"] = table
    out["objects"] = [i for i in insts + _tentative(scene) if i.subscene == table and i.category in small]
    if not out["objects"]:
        raise UnknownObjectError(
            f"nothing to tidy on {table}: no cube, sponge or toy there", None, [_label(i) for i in insts]
        )
    for i in out["objects"]:
        if (why := too_large_to_grasp(i)) is not None:
            raise QueryError(f"cannot tidy up {table}: {why}")
    return out


__all__ = [
    "CATEGORIES",
    "AmbiguousQueryError",
    "InstructionError",
    "ObjectQuery",
    "QueryError",
    "QueryResult",
    "UnknownObjectError",
    "VocabularyError",
    "find_object",
    "too_large_to_grasp",
    "parse_instruction",
    "parse_query",
    "resolve_instruction",
]
