"""Does the tamma policy's perception name every object of a room right, not only the task's?

For each seed, the room ``lerobot-eval`` builds for it (``--env.type=tamma_room``, D435-like noise,
12 scan views per table at 320x240, bench_tamma's setting), then the policy's own perception
(``Perception.load_scan``: segmentation, depth-hole completion, registration, fusion). Every object
on a table is matched to a fused instance (one to one, nearest centre in the table plane within 5
cm) and the instance's name is compared with the object's: its colour, its category (for a toy, its
kind: duck, car, robot). A task fails at the query when its object is missed or misnamed, so these
rates say, over many more objects than the tasks name, what the query will get wrong.

No arm, base or refinement: about 10-20 s per three-table room.

    python benchmarks/bench_tamma_recognition.py --split train --seeds 200-209            # dev
    python benchmarks/bench_tamma_recognition.py --split test --seeds 10009-10018 --tag test
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402
from scipy.optimize import linear_sum_assignment  # noqa: E402

from bench_segmentation import parse_seeds  # noqa: E402  (seed lists such as 100-109 or 1,3,5-7)
from docsection import cpu_line, write_section  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results" / "bench_tamma_recognition.jsonl"


def _commit() -> str:
    """The commit of the tamma_lerobot that runs (a worktree on PYTHONPATH runs its own)."""
    import tamma_lerobot

    try:
        return subprocess.check_output(["git", "rev-parse", "--short", "HEAD"], text=True,
                                       cwd=Path(tamma_lerobot.__file__).resolve().parents[1]).strip()
    except Exception:  # noqa: BLE001 - a tarball without git
        return "unknown"


def _noun(category: str, kind: str | None) -> str:
    return kind if category == "toy" and kind else category


def ask(phrase: str, centre, semantics, tol: float) -> str:
    """What the policy's query makes of ``phrase`` (the words an instruction uses for the object):
    ``ok`` (an instance within ``tol`` of the object), ``other`` (another instance), ``ambiguous`` or
    ``missing``."""
    from tamma_lerobot.perception.query import AmbiguousQueryError, QueryError, find_object

    try:
        res = find_object(phrase, semantics)
    except AmbiguousQueryError:
        return "ambiguous"
    except QueryError:
        return "missing"
    return "ok" if float(np.linalg.norm(np.asarray(res.centre)[:2] - np.asarray(centre)[:2])) <= tol else "other"


def seen_pixels(sim, views) -> dict[str, int]:
    """Each object's pixels over the scan's views (the simulator's segmentation at the views' true
    poses): 0 = no view saw it, so perception could not have found it."""
    names, count = None, None
    for v in views:
        lab = sim.view_segmentation(v)
        if names is None:
            names, count = lab["label_names"], np.zeros(len(lab["label_names"]), np.int64)
        count += np.bincount(lab["labels"].ravel(), minlength=len(names))
    return {} if names is None else {n: int(c) for n, c in zip(names, count, strict=True)}


def match(objects: list[dict], instances: list, tol: float, semantics=None) -> list[dict]:
    """One row per ground-truth object: the instance matched to it (one to one, nearest xy centre
    within ``tol``), whether that instance's colour and noun are the object's, and (with
    ``semantics``) what the query makes of the object's instruction words."""
    rows = []
    if instances and objects:
        G = np.array([o["centre"][:2] for o in objects], float)
        C = np.array([np.asarray(i.centre)[:2] for i in instances], float)
        D = np.linalg.norm(G[:, None] - C[None], axis=-1)
        gi, ci = linear_sum_assignment(np.where(D <= tol, D, 1e3))
        pair = {int(g): int(c) for g, c in zip(gi, ci, strict=True) if D[g, c] <= tol}
    else:
        pair = {}
    for k, o in enumerate(objects):
        row = {"name": o["name"], "colour": o["colour"], "noun": o["noun"], "table": o["table"],
               "seen_px": o.get("seen_px")}
        if k in pair:
            inst = instances[pair[k]]
            noun = _noun(inst.category, getattr(inst, "kind", None))
            row.update(found=True, as_colour=inst.colour, as_noun=noun,
                       colour_ok=inst.colour == o["colour"], noun_ok=noun == o["noun"],
                       error_m=round(float(D[k, pair[k]]), 4))
        else:
            near = float(D[k].min()) if instances else None
            row.update(found=False, nearest_m=None if near is None else round(near, 3))
        if semantics is not None:
            row["query"] = ask(f"the {o['colour']} {o['phrase']}", o["centre"], semantics, tol)
        rows.append(row)
    return rows


def recolour(env, colour: str, seed: int) -> None:
    """A colour chart: every object painted ``colour`` (``appearance.paint_objects``), and the
    episode's scan recorded again through the same camera so perception sees the painted room."""
    from tamma_lerobot.sim.tamma_room.appearance import paint_objects
    from tamma_lerobot.sim.tamma_room.base_map import sim_base_map

    paint_objects(env.sim, colour)
    env.record_scan(seed, sim_base_map(env.sim), key_prefix=f"chart-{colour}/")


def one_room(seed: int, a, cache: Path) -> dict:
    from tamma_lerobot import rig as rigs
    from tamma_lerobot.envs.tamma_room import TammaRoomEnv
    from tamma_lerobot.policies.tamma.configuration_tamma import TammaConfig
    from tamma_lerobot.policies.tamma.perceive import Perception

    rig = f"bench_recognition_{seed}"
    env = TammaRoomEnv(task=getattr(a, "task", "pick_place"), layout=a.layout, width=160, height=120, scan_views=a.scan_views,
                       room_views=0, noise=a.noise, rig=rig, scan_width=a.width, scan_height=a.height,
                       objects="families", object_split=a.split, appearance_noise=a.appearance_noise,
                       pose_error=getattr(a, "pose_error", False))
    try:
        env.reset(seed=seed)
        if a.recolour:
            recolour(env, a.recolour, seed)
        specs = env.sim.object_specs
        gt = [o | {"noun": _noun(o["category"], specs[o["name"]].params.get("kind")),
                   **({"colour": a.recolour} if a.recolour else {}),
                   "phrase": specs[o["name"]].params.get("noun") or o["category"]}
              for o in env.sim.ground_truth_objects() if o["table"]]
        seen = seen_pixels(env.sim, rigs.get(rig, "scan")["views"])
        gt = [o | {"seen_px": seen.get(o["name"], 0)} for o in gt]
        cfg = TammaConfig(cache_dir=str(cache / f"{a.split}_{seed}_{a.recolour}"), rig=rig, templates="family")
        t = time.perf_counter()
        p = Perception(cfg)
        p.load_scan(rigs.get(rig, "scan"))
        secs = time.perf_counter() - t
        insts = [*p.semantics.instances, *getattr(p.semantics, "tentative", [])]
        return {"seed": seed, "split": a.split, "layout": a.layout, "noise": a.noise,
                "appearance_noise": a.appearance_noise, "pose_error": getattr(a, "pose_error", False),
                "task": getattr(a, "task", "pick_place"), "resolution": f"{a.width}x{a.height}",
                "scan_views": a.scan_views, "commit": a.commit, "tag": a.tag, "recolour": a.recolour, "perception_s": round(secs, 1),
                "n_instances": len(insts), "objects": match(gt, insts, a.tolerance, p.semantics)}
    finally:
        env.close()


#: tag suffixes of runs of this work's earlier code on the same rooms, oldest first: "-before" (none of
#: it), "-achromatic" (the orientation-aware white/grey/black), "-sides" (and the side hues),
#: "-categories" (and the scale-tolerant categories), "-scan" (and the scan's station share), "-arcs"
#: (and round bodies seen from one side, the likelier of two exact matches), "-joins" (and an object
#: fused whole and as a piece joined), "-tops" (and blocks told by their flat tops and their tops'
#: colour), "-solid" (and a sparsely seen solid top is no hollow); no suffix: all of it (and a cup
#: told from a mug named a cup by their scores for mug)
STAGES = ("-before", "-achromatic", "-sides", "-categories", "-scan", "-arcs", "-joins", "-tops", "-solid")


def _key(r: dict) -> tuple:
    return r["tag"], r["split"], r["seed"], r.get("recolour")


def table(rows: list[dict]) -> str:
    lines = ["## TaMMa recognition: every object's name (`benchmarks/bench_tamma_recognition.py`)", "",
             "Every object on a table of the room, matched to the policy's fused instances (nearest centre within "
             "5 cm, one to one); its name is right when the instance's colour and category (a toy's kind) are the "
             "object's. Generated rooms with object families, D435-like noise, 12 scan views per table at 320x240, "
             "the policy's classical segmenter, shape-prior depth completion, registration and fusion. "
             f"Machine: {cpu_line()}. A *pose-error* run (`--pose-error`) scans with the "
             "poses the policy gets in `bench_tamma.py` (the base's drifting localisation and the hand-eye "
             "calibration's errors), in the rooms of its `--task`; its *true-poses* twin scans the same rooms with the "
             "true poses; both with `--appearance-noise` (the other runs: true poses, no appearance noise). "
             "A *chart* run paints every object one colour (`--recolour`: train shapes, "
             "dev rooms), so its query column is no measure (most objects share their name). Runs of one name are the "
             "same rooms at successive code: *-before* without this work's changes, *-achromatic* with the "
             "orientation-aware white, grey and black, *-sides* and the side hues, *-categories* and the "
             "scale-tolerant categories, *-scan* and the scan's station share, *-arcs* and round bodies seen from "
             "one side (a geometric circle fit whose radius may change with height) with the query taking the far "
             "likelier of two instances of one name, *-joins* and an object fused whole and as a piece joined, "
             "*-tops* and blocks told from toys by their flat tops and from sponges by their tops' colour, no "
             "suffix all of them and a sparsely seen solid top no hollow.", "",
             "| run | split | commit | rooms | objects | in no scan view | found | colour right (of found) | category right (of found) | "
             "named right (of all) | the query finds it (of all) | median perception s |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    # the train split first, charts after their dev rooms, then by first seed; a run's earlier stages
    # (STAGES: the code before one of this work's changes) above it
    stage = lambda tag: next((i for i, x in enumerate(STAGES) if tag.endswith(x)), len(STAGES))  # noqa: E731
    first = {k: min(r["seed"] for r in rows if (r["tag"], r["split"]) == k) for k in
             dict.fromkeys((r["tag"], r["split"]) for r in rows)}
    chart = {(r["tag"], r["split"]): bool(r.get("recolour")) for r in rows}
    runs = sorted(first, key=lambda k: (k[1] != "train", chart[k], first[k], k[0].removesuffix("-before") if chart[k] else "",
                                        stage(k[0]), k[0]))
    details = []
    for tag, split in runs:
        rs = [r for r in rows if (r["tag"], r["split"]) == (tag, split)]
        objs = [o for r in rs for o in r["objects"]]
        found = [o for o in objs if o["found"]]
        col = sum(o["colour_ok"] for o in found)
        cat = sum(o["noun_ok"] for o in found)
        named = sum(o["colour_ok"] and o["noun_ok"] for o in found)
        asked = Counter(o.get("query") for o in objs)
        unseen = sum(o.get("seen_px") == 0 for o in objs) if any("seen_px" in o for o in objs) else "-"
        secs = sorted(r["perception_s"] for r in rs)
        seeds = sorted(r["seed"] for r in rs)
        commits = ", ".join(sorted({r["commit"] for r in rs}))
        pct = lambda x, n: f"{x}/{n} ({100 * x / max(1, n):.0f}%)"  # noqa: E731
        lines.append(f"| {tag} (seeds {seeds[0]}-{seeds[-1]}, {rs[0]['layout']}) | {split} | {commits} | {len(rs)} | "
                     f"{len(objs)} | {unseen} | {pct(len(found), len(objs))} | {pct(col, len(found))} | {pct(cat, len(found))} | "
                     f"{pct(named, len(objs))} | {'-' if rs[0].get('recolour') else pct(asked['ok'], len(objs))} | "
                     f"{secs[len(secs) // 2]:.1f} |")
        by_col = Counter(o["colour"] for o in objs)
        ok_col = Counter(o["colour"] for o in found if o["colour_ok"])
        conf_col = Counter(f"{o['colour']} -> {o['as_colour']}" for o in found if not o["colour_ok"])
        by_noun = Counter(o["noun"] for o in objs)
        found_noun = Counter(o["noun"] for o in found)
        ok_noun = Counter(o["noun"] for o in found if o["noun_ok"])
        conf_noun = Counter(f"{o['noun']} -> {o['as_noun']}" for o in found if not o["noun_ok"])
        if rs[0].get("recolour"):  # a chart: one colour, the same shapes as its dev rooms
            details += ["", f"**{tag}**: colour confusions: "
                        + (", ".join(f"{k} ({n})" for k, n in conf_col.most_common()) or "none") + "."]
            continue
        details += ["", f"**{tag}, {split} split**: colour right per colour (of all objects of that colour): "
                    + ", ".join(f"{c} {ok_col[c]}/{n}" for c, n in sorted(by_col.items())) + ".",
                    "Found and category right per category: "
                    + ", ".join(f"{c} {found_noun[c]}/{n} found, {ok_noun[c]} right" for c, n in sorted(by_noun.items()))
                    + ".",
                    "Colour confusions: " + (", ".join(f"{k} ({n})" for k, n in conf_col.most_common()) or "none") + ".",
                    "Category confusions: " + (", ".join(f"{k} ({n})" for k, n in conf_noun.most_common()) or "none")
                    + ".",
                    *([] if rs[0].get("recolour") else [
                        "The query on the objects' own words: " + ", ".join(f"{k} {n}" for k, n in asked.most_common())
                        + "; not found by it: " + (", ".join(
                            f"{k}" + (f" x{n}" if n > 1 else "") for k, n in sorted(Counter(
                                f"{o['colour']} {o['noun']} ({o['query']})" for o in objs if o.get("query") != "ok").items()))
                            or "none") + "."])]
    return "\n".join(lines + details)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--split", default="train", choices=("train", "test"))
    ap.add_argument("--seeds", default="200-209")
    ap.add_argument("--layout", default="tables_3")
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--scan-views", type=int, default=12)
    ap.add_argument("--clean", dest="noise", action="store_false")
    ap.add_argument("--appearance-noise", action="store_true")
    ap.add_argument("--pose-error", action="store_true",
                    help="the scan views' poses as the policy gets them in bench_tamma: with the base's drifting "
                         "localisation error and the hand-eye calibration's (the simulator keeps the truth)")
    ap.add_argument("--task", default="pick_place", help="the task whose room each seed builds (rooms differ by task)")
    ap.add_argument("--tolerance", type=float, default=0.05)
    ap.add_argument("--recolour", default=None, metavar="COLOUR",
                    help="a colour chart: paint every object this palette colour (its own-coloured parts)")
    ap.add_argument("--tag", default="dev", help="this run's name in the table (rows of other tags stay)")
    ap.add_argument("--no-doc", action="store_true")
    ap.add_argument("--table-only", action="store_true", help="tabulate the committed results, run nothing")
    ap.add_argument("--out", default=str(RESULTS))
    a = ap.parse_args()
    a.commit = _commit()
    out = Path(a.out)
    cache = Path(tempfile.mkdtemp(prefix="tamma_recognition_"))
    rows = []
    for seed in parse_seeds(a.seeds) if not a.table_only else ():
        r = one_room(seed, a, cache)
        bad = [f"{o['colour']} {o['noun']} -> " + (f"{o['as_colour']} {o['as_noun']}" if o["found"] else "missed")
               + f" [query {o['query']}]" for o in r["objects"] if not (o["found"] and o["colour_ok"] and o["noun_ok"])
               or o["query"] != "ok"]
        print(json.dumps({"seed": seed, "objects": len(r["objects"]), "wrong": bad, "s": r["perception_s"]}),
              flush=True)
        rows.append(r)
    new = {_key(r) for r in rows}
    old = [json.loads(x) for x in out.read_text().splitlines() if x.strip()] if out.exists() else []
    rows = [r for r in old if _key(r) not in new] + rows
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("".join(json.dumps(r, default=str) + "\n" for r in rows))
    text = table(rows)
    print(text)
    if not a.no_doc:
        write_section("bench_tamma_recognition", text)


if __name__ == "__main__":
    sys.exit(main())
