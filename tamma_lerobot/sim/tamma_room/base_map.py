"""What the mobile Panda's base knows of the simulated room: its occupancy map and the subscenes a
user marks on the map app. On hardware both come from the Slamware agent
(``RealMobileBackend.base_map`` / ``pois``); here they are built from the simulator's scene.
"""

from __future__ import annotations

import numpy as np

from tamma_lerobot.planning.navigation import OccupancyGrid, occupancy_from_points


def sim_base_map(sim) -> OccupancyGrid:
    """The base's occupancy grid of a ``TammaRoomSim``: its static shapes rasterised in the base's
    height band (what a complete mapping run gives), 5 cm cells over the room."""
    shapes = [sh for sh in sim.collision_world() if not sh["dynamic"]]
    h = sim.room_half
    return occupancy_from_points(shape_points(shapes, spacing=0.025), resolution=0.05, z_min=0.05, z_max=1.9,
                                 bounds=(-h, -h, h, h))


def sim_pois(sim, seed: int) -> list[dict]:
    """The subscenes of a ``TammaRoomSim`` as a user marks them on the base's map app: a rough centre
    (within 10 cm) and the top height to the nearest 5 cm. Not the simulator's exact poses."""
    rng = np.random.default_rng(int(seed) + 7919)
    out = []
    for t in sim.ground_truth_tables():
        x, y = np.asarray(t["centre"], float) + rng.uniform(-0.1, 0.1, 2)
        out.append({"name": t["name"], "x": float(x), "y": float(y), "z": round(float(t["height"]) * 20) / 20,
                    "kind": t["kind"]})
    return out


def shape_points(shapes: list[dict], spacing: float = 0.025) -> np.ndarray:
    """Points filling each box/cylinder/sphere of ``collision_world()`` (map frame) on a ``spacing``
    lattice, surfaces included: the occupancy of a complete mapping run, for the simulated base."""
    pts = []
    for sh in shapes:
        t, size, T = sh["type"], sh["size"], np.asarray(sh["T"], float)
        if t == "box":
            half = np.asarray(size) / 2
        elif t == "cylinder":
            half = np.array([size[0], size[0], size[1] / 2])
        elif t == "sphere":
            half = np.full(3, size[0])
        else:
            continue  # the floor plane
        axes = [np.linspace(-h, h, max(2, int(np.ceil(2 * h / spacing)) + 1)) for h in half]
        g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        if t == "cylinder":
            g = g[np.hypot(g[:, 0], g[:, 1]) <= size[0] + 1e-9]
        elif t == "sphere":
            g = g[np.linalg.norm(g, axis=1) <= size[0] + 1e-9]
        pts.append(g @ T[:3, :3].T + T[:3, 3])
    return np.concatenate(pts) if pts else np.zeros((0, 3))
