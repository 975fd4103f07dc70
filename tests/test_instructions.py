"""Instructions as users say them: paraphrases, politeness, spatial relations, and the instructions the
policy must refuse in one sentence (a destination it does not know, a category or colour it cannot
ground, two equally good matches, an object too large for the gripper). Hand-built scenes, so every
expected answer is known."""

import math

import numpy as np
import pytest

from tamma_lerobot.perception.query import (
    AmbiguousQueryError,
    InstructionError,
    QueryError,
    UnknownObjectError,
    VocabularyError,
    find_object,
    parse_instruction,
    parse_query,
    resolve_instruction,
)
from tamma_lerobot.perception.semantics import ObjectInstance


def _inst(i, cat, col, sub, xy, extent=(0.05, 0.05, 0.05), kind=None, z=0.75):
    sc = {"category": {cat: 1.0}, "colour": {col: 1.0}, "confidence": 1.0}
    ext = np.asarray(extent, float)
    return ObjectInstance(i, cat, col, np.array([xy[0], xy[1], z + ext[2] / 2]), np.zeros((30, 3)), ext, sub,
                          5, sc, kind, support_height=z)


def _one_line(err) -> str:
    msg = str(err.value)
    assert "\n" not in msg and len(msg) < 400, msg
    return msg


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("Put the red cup on the white plate", {"kind": "pick_place", "object": "red cup", "target": "white plate"}),
        ("Stack the green cube on top of the blue cube",
         {"kind": "stack", "object": "green cube", "target": "blue cube"}),
        ("pour water from the green bottle into the blue mug",
         {"kind": "pour", "object": "green bottle", "target": "blue mug"}),
        ("Please tidy up table_1 using the brown basket",
         {"kind": "tidy_up", "table": "table_1", "into": "brown basket"}),
        ("Could you please place the sponge in the bowl, thanks",
         {"kind": "pick_place", "object": "sponge", "target": "bowl"}),
        ("Robot, bring the red cup to the white plate please",
         {"kind": "pick_place", "object": "red cup", "target": "white plate"}),
        ("Move the cup next to the plate to the basket",
         {"kind": "pick_place", "object": "cup next to the plate", "target": "basket"}),
        ("Move the cube on the plate to the basket",
         {"kind": "pick_place", "object": "cube on the plate", "target": "basket"}),
        ("Put the cleaning sponge in the pot", {"kind": "pick_place", "object": "cleaning sponge", "target": "pot"}),
    ],
)
def test_paraphrases_parse_to_the_task_they_mean(text, expected):
    assert parse_instruction(text) == expected


def test_relations_are_parsed_into_the_phrase_never_glued_to_a_word():
    q = parse_query("the cup next to the white plate")
    assert q.categories == ("cup",) and q.relation == "next_to" and q.unknown_words == ()
    assert q.anchor.categories == ("plate",) and q.anchor.colour == "white"
    q = parse_query("the red cube to the left of the blue mug on table_1")
    assert (q.relation, q.subscene, q.colour) == ("left_of", "table_1", "red")
    assert parse_query("the plastic cup").ignored_words == ("plastic",)
    assert parse_query("plate to the basket").problem() is not None  # two objects in one phrase


def test_bring_me_and_two_readings_are_refused_in_one_sentence():
    with pytest.raises(InstructionError) as e:
        parse_instruction("Bring me the red cup")
    assert "where" in _one_line(e)
    with pytest.raises(InstructionError):
        parse_instruction("Give the red cup to me")
    with pytest.raises(InstructionError) as e:  # the cube -> "plate in the basket", or "cube on the plate" -> basket
        parse_instruction("Put the cube on the plate in the basket")
    assert "2 ways" in _one_line(e)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("Move the banana to the white plate", ("knows no object called 'banana'", "cup", "sponge")),
        ("Move the fuchsia cup to the white plate", ("cannot tell the colour 'fuchsia'", "red", "blue")),
        ("Stack the wobbly cube onto the blue cube", ("does not understand 'wobbly'",)),
        ("Put the red cup next to the unicorn on the plate", ("unicorn",)),
    ],
)
def test_words_the_policy_cannot_ground_are_refused_with_what_it_knows(text, words):
    with pytest.raises(VocabularyError) as e:
        parse_instruction(text)
    msg = _one_line(e)
    for w in words:
        assert w in msg, msg


@pytest.fixture
def table_scene():
    """table_1 seen from the robot at the origin facing +x: a white plate at (2, 0); a red cup beside
    it (2, 0.12, left as seen from the robot) and a blue cup beside it on the other side (2, -0.14);
    a green cup farther off (2.3, 0.3); a red cube on the plate, a red cube elsewhere on the table;
    a brown basket on table_2."""
    return [
        _inst(0, "plate", "white", "table_1", (2.0, 0.0), (0.2, 0.2, 0.02)),
        _inst(1, "cup", "red", "table_1", (2.0, 0.16), (0.07, 0.07, 0.09)),
        _inst(2, "cup", "blue", "table_1", (2.0, -0.19), (0.07, 0.07, 0.09)),
        _inst(3, "cup", "green", "table_1", (2.35, 0.45), (0.07, 0.07, 0.09)),
        _inst(4, "cube", "red", "table_1", (2.02, 0.01), z=0.77),
        _inst(5, "cube", "red", "table_1", (2.3, -0.3)),
        _inst(6, "basket", "brown", "table_2", (0.0, 2.0), (0.3, 0.22, 0.12)),
    ]


def test_next_to_and_on_resolve_against_the_scene(table_scene):
    t = resolve_instruction("Move the cube on the plate to the basket", table_scene)
    assert t["object"].instance.id == 4 and t["target"].instance.id == 6
    # two cups touch the plate: "the cup next to the plate" is ambiguous, and says which they are
    with pytest.raises(AmbiguousQueryError) as e:
        resolve_instruction("Move the cup next to the plate to the basket", table_scene)
    assert {c.id for c in e.value.candidates} >= {1, 2} and "red cup" in _one_line(e)
    # the green cup is not next to anything: without the red and blue ones it is the nearest, clearly
    far = [i for i in table_scene if i.id not in (1, 2)]
    assert find_object("the cup next to the plate", far).instance.id == 3
    assert find_object("the red cup next to the white plate", table_scene).instance.id == 1
    with pytest.raises(UnknownObjectError, match="nothing on the white plate is a cup"):
        find_object("the cup on the plate", table_scene)
    with pytest.raises(UnknownObjectError, match="what"):
        find_object("the cup next to the pot", table_scene)


def test_left_of_needs_a_viewpoint_and_then_resolves_in_its_frame(table_scene):
    with pytest.raises(VocabularyError) as e:
        find_object("the cup to the left of the plate", table_scene)
    assert "depends on where" in _one_line(e)
    robot = (0.0, 0.0, 0.0)  # facing +x: its left is +y
    assert find_object("the cup to the left of the plate", table_scene, viewpoint=robot).instance.id == 1
    assert find_object("the cup right of the plate", table_scene, viewpoint=robot).instance.id == 2
    turned = (4.0, 0.0, math.pi)  # from the other side of the table, left and right swap
    assert find_object("the cup to the left of the plate", table_scene, viewpoint=turned).instance.id == 2
    t = resolve_instruction("Put the cup left of the plate in the basket", table_scene, viewpoint=robot)
    assert t["object"].instance.id == 1


def test_two_equal_matches_and_an_object_too_large_end_the_task_with_a_reason(table_scene):
    with pytest.raises(AmbiguousQueryError) as e:
        resolve_instruction("Move the red cube to the basket", table_scene)
    assert "table" in _one_line(e) or "colour" in _one_line(e)
    big = [*table_scene, _inst(7, "cube", "yellow", "table_1", (1.8, -0.3), (0.14, 0.14, 0.14))]
    with pytest.raises(QueryError) as e:
        resolve_instruction("Move the yellow cube to the basket", big)
    msg = _one_line(e)
    assert "too large for the gripper" in msg and "14 cm" in msg
    # a cube a little wider than the hand's opening by the fusion's footprint slack is not refused
    slack = [*table_scene, _inst(7, "cube", "yellow", "table_1", (1.8, -0.3), (0.085, 0.085, 0.06))]
    assert resolve_instruction("Move the yellow cube to the basket", slack)["object"].instance.id == 7


def test_a_refused_instruction_ends_the_episode_with_its_reason_and_the_base_stopped():
    """The policy's episode job: the refusal is the report's one-line message, the base is told to stop."""
    from tamma_lerobot.policies.tamma.configuration_tamma import TammaConfig
    from tamma_lerobot.policies.tamma.pipeline import make_episode_job

    class Robot:
        time_s = 0.0

        def __init__(self):
            self.base_cmds = []

        def set_base_velocity(self, v, w):
            self.base_cmds.append((v, w))

    published = []
    for text, word in (("Bring me the red cup", "where"), ("Move the banana to the plate", "banana")):
        robot = Robot()
        rep = make_episode_job(TammaConfig(), text, published.append)(robot)
        assert rep["stage"] == "abort" and not rep["success"] and word in rep["message"]
        assert "\n" not in rep["message"] and robot.base_cmds[-1] == (0.0, 0.0)
    assert published and published[-1]["stage"] == "abort"


def test_every_instruction_the_benchmark_generates_parses_back_to_its_objects():
    """The env's sentences, for every pair of catalogue objects and each task kind, parse under the
    stricter vocabulary into the phrases they were made from."""
    from tamma_lerobot.envs.tamma_room import instruction
    from tamma_lerobot.objects.shapes import describe
    from tamma_lerobot.sim.tamma_room.objects import catalogue

    specs = catalogue()
    n = 0
    for kind in ("pick_place", "stack", "pour"):
        for a in specs:
            for b in specs:
                if a == b:
                    continue
                t = parse_instruction(instruction({"kind": kind, "object": a, "target": b}, specs))
                assert t == {"kind": kind, "object": describe(specs[a]), "target": describe(specs[b])}, (kind, a, b)
                n += 1
    t = parse_instruction(instruction({"kind": "tidy_up", "table": "table_2", "into": "basket"}, specs))
    assert t == {"kind": "tidy_up", "table": "table_2", "into": describe(specs["basket"])}
    assert n == 3 * len(specs) * (len(specs) - 1)


def test_every_toy_noun_names_its_own_kind():
    """The env names a family toy by its noun ("blue toy car", "blue toy robot"); each noun parses to
    its own kind, so a room with a blue car and a blue robot gets an instruction that names one of
    them (the robot was once "blue toy", which the car matched as well: dev room tables_10/200)."""
    from tamma_lerobot.objects.family_templates import TOYS
    from tamma_lerobot.perception.query import parse_query

    for kind, (_, noun) in TOYS.items():
        q = parse_query(f"blue {noun}")
        assert q.categories == ("toy",) and q.kind == kind, (noun, q)
