"""Noisy wrist depth for the TaMMa room: the D435-like noise model of the ARX5 desk
(``tamma_lerobot.sim.arx5_desk.noise``: edge holes, stereo shadow, axial noise, 1 mm quantisation,
speckle) plus material-dependent dropouts on the room's transparent and reflective objects.

Materials of the room (``MATERIALS``; the simulator renders every object as opaque coloured
primitives, so this list is a choice made here, not something the renderer knows):

- ``bottle``: clear **glass**. An active stereo camera gets almost no depth on clear glass: the
  projector's pattern passes through and the surface has no texture. 97 % of its pixels are lost (in
  blobs), the few that survive read the glass surface.
- ``pot``: polished **steel** (only in the ``four_subscenes`` layout). Specular highlights and
  mirrored texture make stereo matching fail in patches: 60 % of its pixels are lost.

In a room of object families (``TammaRoomSim(objects="families")``) each instance carries its own
material (``spec.params["material"]``): its glass bottles and steel pots get these dropouts
(``DROPOUT_BY_MATERIAL``), its plastic bottles and enamel pots none (``room_materials``).

Everything else (ceramic mugs and plate, plastic cups, cardboard, wood) is diffuse: only the generic
noise applies. Real glass often returns the depth of what lies *behind* it rather than nothing; that
is not modelled (holes only), which is the easier case for completion.

The object pixels come from ``sim.segmentation`` (ground truth): it places the simulated dropouts,
nothing else. Estimators never see it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from tamma_lerobot.sim.arx5_desk.noise import D435NoiseConfig, add_d435_noise

#: object name -> (material, probability that a blob of its pixels gets no depth)
MATERIALS: dict[str, tuple[str, float]] = {"bottle": ("glass", 0.97), "pot": ("steel", 0.60)}
DEFAULT_TRANSPARENT: tuple[str, ...] = tuple(MATERIALS)
#: material -> probability that a blob of its pixels gets no depth (the families' own materials)
DROPOUT_BY_MATERIAL: dict[str, float] = {"glass": 0.97, "steel": 0.60}


def room_materials(sim) -> dict[str, tuple[str, float]]:
    """name -> (material, dropout probability) of the room's transparent and reflective objects: a
    family instance by its own ``params["material"]``, a catalogue object by its name (``MATERIALS``)."""
    out = {}
    for name, spec in sim.object_specs.items():
        material = spec.params.get("material")
        if material is None and name in MATERIALS:
            out[name] = MATERIALS[name]
        elif material in DROPOUT_BY_MATERIAL:
            out[name] = (material, DROPOUT_BY_MATERIAL[material])
    return out


def _blobs(shape, p: float, blob_px: int, rng: np.random.Generator) -> np.ndarray:
    """Random mask of square blobs (side ``blob_px``), each set with probability p (the noise model's
    dropout pattern)."""
    b = max(1, int(blob_px))
    h, w = -(-shape[0] // b), -(-shape[1] // b)
    low = rng.random((h, w)) < p
    return np.repeat(np.repeat(low, b, axis=0), b, axis=1)[: shape[0], : shape[1]]


def _frame_parts(frame):
    """(depth, T_map_cam, fx) of a ``render_view``/``render_wrist`` dict or an ``RGBDView``."""
    if isinstance(frame, dict):
        depth, T, intr = frame.get("depth"), frame.get("T_map_cam"), frame.get("intrinsics")
        fx = intr["fx"] if isinstance(intr, dict) else getattr(intr, "fx", None)
    else:
        depth, T, intr = (
            getattr(frame, "depth", None),
            getattr(frame, "T_map_cam", None),
            getattr(frame, "intrinsics", None),
        )
        fx = intr["fx"] if isinstance(intr, dict) else getattr(intr, "fx", None)
    if depth is None or T is None or fx is None:
        raise ValueError(
            "frame needs depth, T_map_cam and intrinsics: pass sim.render_view(T) / render_wrist() "
            "or an RGBDView"
        )
    return np.asarray(depth, np.float32), np.asarray(T, float), float(fx)


def material_mask(sim, T_map_cam, names) -> np.ndarray:
    """(H, W) bool: pixels of the named objects seen from ``T_map_cam`` (ground-truth segmentation)."""
    seg = sim.segmentation(T_map_cam)
    idx = [seg["label_names"].index(n) for n in names if n in seg["label_names"]]
    return np.isin(seg["labels"], idx) if idx else np.zeros(seg["labels"].shape, bool)


def noisy_depth(
    sim,
    frame,
    rng: np.random.Generator,
    transparent=DEFAULT_TRANSPARENT,
    config: D435NoiseConfig | None = None,
) -> np.ndarray:
    """D435-like noisy copy (float32 m, 0 = no depth) of ``frame``'s clean depth.

    ``transparent``: object names of the room treated as transparent/reflective: a sequence of names
    (dropout probability from ``MATERIALS``, 0.97 for a name not listed there) or a dict name ->
    dropout probability. Objects that the layout does not hold are ignored. Left at its default
    in a room of object families, the room's own materials (``room_materials``).
    """
    depth, T, fx = _frame_parts(frame)
    cfg = config or D435NoiseConfig()
    if transparent is DEFAULT_TRANSPARENT and getattr(sim, "object_set", "catalogue") == "families":
        transparent = {n: p for n, (_, p) in room_materials(sim).items()}
    if isinstance(transparent, dict):
        probs = {str(k): float(v) for k, v in transparent.items()}
    else:
        probs = {str(n): MATERIALS.get(str(n), ("glass", 0.97))[1] for n in (transparent or ())}
    bad = [n for n, p in probs.items() if not 0.0 <= p <= 1.0]
    if bad:
        raise ValueError(f"dropout probabilities must lie in [0, 1]: {bad}")
    noisy = add_d435_noise(
        depth, rng, fx_px=fx, transparent_mask=None, config=replace(cfg, transparent_dropout=0.0)
    )
    if probs:
        # a posed view is labelled as it was rendered (``scan.sim_scan``'s without the robot)
        seg = (sim.segmentation(T, size=(depth.shape[1], depth.shape[0])) if isinstance(frame, dict)
               else sim.view_segmentation(frame))
        names = seg["label_names"]
        for n, p in probs.items():
            if n not in names or p <= 0:
                continue
            m = seg["labels"] == names.index(n)
            if m.any():
                noisy[m & _blobs(depth.shape, p, cfg.blob_px, rng)] = 0.0
    return noisy


def wrist_like_view(
    sim,
    name: str,
    distance_m: float = 0.5,
    height_m: float = 0.35,
    azimuth_offset_rad: float = 0.0,
    ground_truth: dict | None = None,
) -> dict:
    """A wrist-camera-like frame (``render_view``) aimed at object ``name``'s centre from ``distance_m``
    away horizontally and ``height_m`` above it, approaching from outside its table (from the table's
    centre through the object, turned by ``azimuth_offset_rad``). For benchmarks and tests: the pose is
    not checked for reachability. The object's ground-truth centre only aims the camera."""
    import math

    from tamma_lerobot.teleoperators.scanner.scan_plan import look_at

    gt = ground_truth or {o["name"]: o for o in sim.ground_truth_objects()}
    if name not in gt:
        raise ValueError(f"no object {name!r} in this layout: {sorted(gt)}")
    o = gt[name]
    c = np.asarray(o["centre"], float)
    tabs = {t["name"]: t for t in sim.ground_truth_tables()}
    tc = np.asarray(tabs[o["table"]]["centre"], float) if o.get("table") in tabs else c[:2] - [0.0, 1.0]
    d = c[:2] - tc
    a = (math.atan2(d[1], d[0]) if np.linalg.norm(d) > 1e-3 else 0.0) + azimuth_offset_rad
    cam = np.array([c[0] + distance_m * math.cos(a), c[1] + distance_m * math.sin(a), c[2] + height_m])
    return sim.render_view(look_at(cam, c))


__all__ = ["DEFAULT_TRANSPARENT", "DROPOUT_BY_MATERIAL", "MATERIALS", "material_mask", "noisy_depth",
           "room_materials", "wrist_like_view"]
