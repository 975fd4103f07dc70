"""One TaMMa task episode, from instruction to done, as a job for ``executor.RobotLink``.

Stages (each timed into the report's ``timings_s``, wall clock):

1. ``parse``: the instruction into a task (``perception.query.parse_instruction``).
2. ``memory``: the scene memory of the scan (built once per scan, then loaded from the cache) with
   its semantic instances.
3. ``query``: the object and destination instances, their coarse positions and subscenes, answered
   by the initial (coarse) Gaussians.
4. ``navigation`` + ``refinement``: the base drives towards the coarse target while the target's
   subscene is refined and the poses are estimated from depth (``concurrent=True``, the paper's
   "moving while optimising"), or one after the other (``concurrent=False``).
5. ``imagination``: the placement pose from the edited scene memory (``imagine=True``).
6. ``execution``: the perceived-world task runner grasps, carries, places or pours; its planning
   time is reported apart (``planning``).

A long task ("Pour ..., discard ..., and place ...") runs stages 4-6 once per step; a subscene is
refined once, and an object the robot has moved keeps the pose where it was let go.
"""

from __future__ import annotations

import re
import threading
import time
from contextlib import contextmanager

import numpy as np

from tamma_lerobot import rig as rigs

from tamma_lerobot.objects.shapes import describe

from .errors import NotInScan, TaskAborted
from .world import WorldModel, perceived_runner


class Timer:
    def __init__(self):
        self.t0 = time.perf_counter()
        self.timings: dict[str, float] = {}
        self.marks: dict[str, float] = {}
        self._open: dict[str, float] = {}  # stages running now: their start

    @contextmanager
    def stage(self, name: str):
        t = time.perf_counter()
        self._open[name] = t
        try:
            yield
        finally:
            self._open.pop(name, None)
            self.timings[name] = self.timings.get(name, 0.0) + time.perf_counter() - t

    def current(self) -> dict[str, float]:
        """Each stage's time so far, a running one's (another thread's ``stage``) up to now."""
        now = time.perf_counter()
        out = dict(self.timings)
        for name, t in list(self._open.items()):
            out[name] = out.get(name, 0.0) + now - t
        return out

    def mark(self, name: str) -> None:
        self.marks.setdefault(name, time.perf_counter() - self.t0)


def look_summary(looks: list[dict]) -> dict:
    """How often the closed-loop look fired and by how much it moved the poses: ``n`` looks,
    ``found`` (the object was found in the view), ``moved`` (its pose was updated), the median and
    largest move (mm)."""
    moved = [float(x["moved_mm"]) for x in looks if x.get("found") and "moved_mm" in x]
    return {"n": len(looks), "found": sum(bool(x.get("found")) for x in looks), "moved": len(moved),
            "median_mm": round(float(np.median(moved)), 1) if moved else None,
            "max_mm": round(max(moved), 1) if moved else None}


def make_episode_job(cfg, instruction: str, publish):
    def job(robot):
        report = {"instruction": instruction, "world": cfg.world, "success": False, "stage": None, "message": ""}
        timer = Timer()
        runner = None
        live = {}  # the task runner, once there is one (its planning time goes into the report)

        def now(runner_=None) -> dict:
            """The report as it stands, with every stage's time so far."""
            if runner_ is not None:
                live["runner"] = runner_
            rep = {k: v for k, v in report.items() if k != "snapshot"}
            rep["timings_s"] = {k: round(v, 3) for k, v in timer.current().items()}
            rep["marks_s"] = {k: round(v, 3) for k, v in dict(timer.marks).items()}
            rep["wall_s"] = round(time.perf_counter() - timer.t0, 3)
            rep["sim_s"] = round(robot.time_s, 2)
            if live.get("runner") is not None:
                r = live["runner"]
                rep["timings_s"]["planning"] = round(r.stats.plan_wall_s, 3)
                rep["looks"] = list(r.look_log)  # the closed loop so far: every look and what it moved
                rep["empty_grasps"] = list(r.grasp_log)
                rep["looks_summary"] = look_summary(r.look_log)
            return rep

        def snapshot(runner_=None):
            publish(now(runner_))

        report["snapshot"] = snapshot  # the episode publishes what it has before execution starts
        # and whoever ends the episode early (the env, at success) can ask for the times up to then
        rigs.publish(cfg.rig, "policy_report_now", now)
        try:
            out, runner = _episode(cfg, instruction, robot, timer, report)
            report.update({k: v for k, v in out.items() if k in ("success", "stage", "message", "liquid_ml", "steps")})
        except TaskAborted as err:
            report.update(stage="abort", message=str(err))
        finally:
            robot.set_base_velocity(0.0, 0.0)
            report.pop("snapshot", None)
            snapshot(runner)
        return report

    return job


def _episode(cfg, instruction: str, robot, timer: Timer, report: dict):
    from tamma_lerobot.perception.query import parse_instruction

    with timer.stage("parse"):
        try:
            task_words = parse_instruction(instruction)
        except ValueError as err:
            raise TaskAborted(str(err)) from err
    base_map = rigs.require(cfg.rig, "base_map", "base map", "run with --env.type=tamma_room, or publish the "
                            "Hermes map (robot backend base_map())")
    if cfg.world == "oracle":
        world, task = _oracle_world(cfg, task_words, base_map)
        perceive = None
    else:
        from .perceive import Perception

        perceive = Perception(cfg, timer)
        report["perception"] = perceive.report  # filled as perception goes: an aborted episode keeps it too
        with timer.stage("memory"):
            perceive.load_scan(rigs.require(cfg.rig, "scan", "scan", "run with --env.type=tamma_room (it scans each "
                                            "episode's room) or set --policy.scan_root to a recorded scan"))
        try:
            with timer.stage("query"):
                world, task = perceive.coarse_world(task_words, base_map, viewpoint=robot.base_pose())
        except NotInScan as err:
            if not cfg.search_looks:
                raise
            with timer.stage("search"):
                world, task = _search(cfg, perceive, robot, task_words, base_map, err, report)
    report["task"] = task
    steps = task["steps"] if task["kind"] == "long" else [task]
    pour_source = next((st["object"] for st in steps if st["kind"] == "pour"), None)
    runner = perceived_runner(robot, world, pour_source=pour_source, verbose=cfg.verbose,
                              look=cfg.look and cfg.world != "oracle", look_radius_m=cfg.station_spread_m,
                              look_min_score=cfg.fine_min_score)
    results = []
    for k, step in enumerate(steps):
        if perceive is not None:
            _refine_while_moving(cfg, perceive, runner, world, step, timer, report)
            runner.placement_override = None
            # an object the robot has moved is no longer where the memory shows it: no imagination
            if cfg.imagine and step["kind"] in ("pick_place", "stack") and step["object"] not in world.moved:
                with timer.stage("imagination"):
                    runner.placement_override = perceive.imagine(world, step, report)
        if k == 0:
            timer.mark("execution_start")
            if perceive is not None and cfg.rerun_dir:
                _record(cfg, perceive, world, step, report, runner)
            report["snapshot"](runner)
        with timer.stage("execution"):
            out = runner.run(step)
        results.append(out)
        if not out["success"]:
            break
    if task["kind"] != "long":
        return results[0], runner
    last = results[-1]
    out = {"task": task, "kind": "long", "success": len(results) == len(steps) and all(r["success"] for r in results),
           "stage": None if last["success"] else f"step{len(results)}/{last['stage']}",
           "message": last.get("message", ""), "steps": [{"task": r["task"], "success": r["success"],
                                                          "stage": r["stage"]} for r in results]}
    if "liquid_ml" in results[0]:
        out["liquid_ml"] = results[0]["liquid_ml"]
    return out, runner


def next_spot(spots, base_xy, tried=(), near_m: float = 0.10):
    """The spot (``perception.search.SearchSpot``) to look at next, or None, among those not within
    ``near_m`` of a spot ``tried`` (aims, map xy) already: spots holding stray points first (points on
    a table that fused into no instance are something there; an unseen patch may hold nothing), and
    within each kind, on the table nearest the robot, its first (spots come largest first). Driving
    between tables costs more than a look."""
    left = [sp for sp in spots if all(float(np.hypot(*(sp.aim[:2] - np.asarray(t)[:2]))) > near_m for t in tried)]
    left = [sp for sp in left if sp.stray > 0] or left
    if not left:
        return None
    at = np.asarray(base_xy, float)[:2]
    table = min({sp.table for sp in left},
                key=lambda t: min(float(np.hypot(*(sp.aim[:2] - at))) for sp in left if sp.table == t))
    return next(sp for sp in left if sp.table == table)


def _search(cfg, perceive, robot, task_words: dict, base_map, err: NotInScan, report: dict):
    """The query found nothing it names: look with the wrist camera where the scan did not show the
    tables (``perception.search``), at most ``cfg.search_looks`` times, and ask again after each look
    (whose view then counts as seen). Returns the world and task once the query answers; raises
    ``TaskAborted`` saying where it looked."""
    q = err.query
    if q is None or not (q.categories or q.colour) or getattr(q, "relation", None) is not None:
        raise err
    if q.subscene and q.subscene not in perceive.tables:
        raise err  # a table the scan does not have: nothing to search
    tables = [q.subscene] if q.subscene else None
    entry = report["search"] = {"for": q.text, "looks": [], "found": False}
    runner = None
    last, tried = err, []
    while len(entry["looks"]) < int(cfg.search_looks):
        sp = next_spot(perceive.search_spots(tables), robot.base_pose(), tried)
        if sp is None:
            break
        if runner is None:
            runner = perceived_runner(robot, perceive.scene_world(base_map), look=False, verbose=cfg.verbose,
                                      log_name="tamma-search")
        tried.append(sp.aim)
        what = f"search for the {last.query.text if last.query is not None else q.text}"
        look = {**sp.to_dict(), "t_s": round(robot.time_s, 1)}
        entry["looks"].append(look)
        frame, why = runner.search_view(sp.aim, what)
        if frame is None:
            look["why_not"] = why
            continue
        look["added"] = [i.description for i in perceive.add_search_views([frame], sp.table)]
        try:
            world, task = perceive.coarse_world(task_words, base_map, viewpoint=robot.base_pose())
        except NotInScan as e:
            last = e
            continue
        entry["found"] = True
        return world, task
    n = len(entry["looks"])
    if not n:
        raise TaskAborted(f"{err}; the scan showed all of {q.subscene or 'every table'}: nothing is left to search")
    raise TaskAborted(f"{last}; {n} look{'s' if n != 1 else ''} at what the scan did not show "
                      f"({', '.join(sorted({x['table'] for x in entry['looks']}))}) found it neither")


def _record(cfg, perceive, world, task, report, runner) -> None:
    import logging
    from pathlib import Path

    from .rerun_record import record_perception_rrd

    key = str((rigs.get(cfg.rig, "scan") or {}).get("key", "scan")).replace("/", "_")
    try:
        report["rrd"] = str(record_perception_rrd(Path(cfg.rerun_dir).expanduser() / f"{key}.rrd", perceive, world,
                                                  task, report, placement=runner.placement_override))
    except Exception as err:  # noqa: BLE001 - a picture must never stop the robot
        logging.getLogger(__name__).warning("rerun recording failed: %s", err)


def _coarse_target(world: WorldModel, task: dict) -> np.ndarray:
    if task["kind"] == "tidy_up":
        t = world.tables[task["table"]]
        return np.array([*t["centre"], t["height"]])
    return np.asarray(world.objects[task["object"]]["centre"], float)


def _refine_while_moving(cfg, perceive, runner, world, task, timer, report) -> None:
    """Refine the subscenes the task touches; with ``concurrent`` the base drives towards the coarse
    target meanwhile (the refinement runs in a thread; torch releases the GIL while it computes)."""
    subscenes = perceive.task_subscenes(world, task)
    err: list[BaseException] = []

    def refine():
        try:
            with timer.stage("refinement"):
                perceive.refine(world, task, subscenes)
        except BaseException as e:  # noqa: BLE001 - re-raised in the runner's thread
            err.append(e)

    target = _coarse_target(world, task)
    if cfg.concurrent:
        th = threading.Thread(target=refine, name="tamma-refine", daemon=True)
        th.start()
        timer.mark("first_base_motion")
        with timer.stage("navigation"):
            try:
                runner.navigate_to_reach(target, what="coarse target")
            except Exception as e:  # noqa: BLE001 - the runner will navigate again with the refined pose
                report["coarse_navigation"] = str(e)
        with timer.stage("wait_refinement"):
            th.join()
    else:
        refine()
        timer.mark("first_base_motion")
        with timer.stage("navigation"):
            try:
                runner.navigate_to_reach(target, what="coarse target")
            except Exception as e:  # noqa: BLE001
                report["coarse_navigation"] = str(e)
    if err:
        raise TaskAborted(f"refinement failed: {err[0]}") from err[0]


def _oracle_world(cfg, task_words: dict, base_map):
    """UPPER BOUND: ground-truth poses from the simulator on the rig, named as the instruction names them."""
    sim = rigs.require(cfg.rig, "room_sim", "simulator", "policy.world=oracle needs the simulated room in this process "
                       "(--env.type=tamma_room)")
    objs = {o["name"]: o for o in sim.ground_truth_objects()}
    tables = {t["name"]: t for t in sim.ground_truth_tables()}

    def find(words: str) -> str:
        words = re.sub(r"\s+(?:on|at|from|in)\s+(?:the\s+)?\w+$", "", words)  # "green bottle on the shelf"
        hits = [n for n in objs if describe(sim.object_specs[n]) == words or n == words.replace(" ", "_")]
        if len(hits) != 1:
            raise TaskAborted(f"{words!r} names {len(hits)} objects in the room")
        return hits[0]

    def named(words: dict) -> dict:
        t = {"kind": words["kind"]}
        if t["kind"] == "tidy_up":
            t.update(table=words["table"], into=find(words["into"]))
        else:
            t.update(object=find(words["object"]), target=find(words["target"]))
        return t

    if task_words["kind"] == "long":
        task = {"kind": "long", "steps": [named(w) for w in task_words["steps"]]}
    else:
        task = named(task_words)
    world = WorldModel(objects=objs, tables=tables, base_map=base_map)
    return world, task
