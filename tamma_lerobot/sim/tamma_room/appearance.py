"""What a real colour camera adds to the room's images: lighting that differs from room to room, and
sensor noise on every frame.

- **Lighting**, drawn once per episode: the two directional lights' diffuse intensity scaled by
  ``light_scale`` (default 0.6-1.4), the headlight's ambient by ``ambient_scale`` (0.7-1.3), and the
  light directions tilted by up to ``tilt_deg`` (15 deg). Rooms lit by daylight through a window
  and by ceiling lamps differ that much.
- **Colour**: a per-episode white balance, a gain per channel in ``1 +- white_balance`` (4 %, an
  auto white balance's error under mixed light).
- **Noise** on every frame: Gaussian with ``noise_sigma`` (2.0 of 255) plus shot noise proportional
  to the square root of the intensity (``shot_gain``). The result is rounded to 8 bits.

``Appearance(rng).apply(sim)`` sets the lighting in the simulator's model (``restore`` puts the
model's own values back). ``Appearance.rgb(image)`` turns a rendered frame into a noisy one. The
env uses both when ``--env.appearance_noise=true``, for the scan and for the wrist stream.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tamma_lerobot.geometry.transforms import from_rotvec


@dataclass(frozen=True)
class AppearanceConfig:
    light_scale: tuple[float, float] = (0.6, 1.4)
    ambient_scale: tuple[float, float] = (0.7, 1.3)
    tilt_deg: float = 15.0
    white_balance: float = 0.04
    noise_sigma: float = 2.0
    shot_gain: float = 0.25

    def __post_init__(self):
        for k in ("light_scale", "ambient_scale"):
            lo, hi = getattr(self, k)
            if not 0.0 <= lo <= hi:
                raise ValueError(f"AppearanceConfig.{k}={getattr(self, k)}: need 0 <= low <= high")
        if min(self.tilt_deg, self.white_balance, self.noise_sigma, self.shot_gain) < 0:
            raise ValueError("AppearanceConfig: tilt_deg, white_balance, noise_sigma and shot_gain must be >= 0")


def _tilt(d: np.ndarray, rng: np.random.Generator, max_rad: float) -> np.ndarray:
    """``d`` (a unit direction) turned by up to ``max_rad`` about a random horizontal axis."""
    a = rng.uniform(0.0, 2.0 * math.pi)
    axis = np.array([math.cos(a), math.sin(a), 0.0])
    d2 = from_rotvec(axis * rng.uniform(0.0, max_rad), np.zeros(3))[:3, :3] @ d
    return d2 / np.linalg.norm(d2)


class Appearance:
    """One episode's lighting and colour response (see the module docstring)."""

    def __init__(self, rng: np.random.Generator, config: AppearanceConfig | None = None):
        self.cfg = config or AppearanceConfig()
        self._rng = rng
        self.light_scale = float(rng.uniform(*self.cfg.light_scale))
        self.ambient_scale = float(rng.uniform(*self.cfg.ambient_scale))
        self.gains = 1.0 + rng.uniform(-self.cfg.white_balance, self.cfg.white_balance, 3)
        self._tilt_seed = int(rng.integers(0, 2**31 - 1))
        self._saved: dict | None = None

    def apply(self, sim) -> None:
        """Set this episode's lighting in ``sim.model`` (its own values are kept for ``restore``)."""
        m = sim.model
        self.restore(sim)
        self._saved = {"model": m, "diffuse": m.light_diffuse.copy(), "dir": m.light_dir.copy(),
                       "ambient": m.vis.headlight.ambient.copy(), "head_diffuse": m.vis.headlight.diffuse.copy()}
        rng = np.random.default_rng(self._tilt_seed)
        m.light_diffuse[:] = np.clip(self._saved["diffuse"] * self.light_scale, 0.0, 1.0)
        for k in range(m.nlight):
            m.light_dir[k] = _tilt(np.asarray(self._saved["dir"][k], float), rng, math.radians(self.cfg.tilt_deg))
        m.vis.headlight.ambient[:] = np.clip(self._saved["ambient"] * self.ambient_scale, 0.0, 1.0)
        m.vis.headlight.diffuse[:] = np.clip(self._saved["head_diffuse"] * self.light_scale, 0.0, 1.0)

    def restore(self, sim) -> None:
        """Put back the lighting ``apply`` changed (if the model is still the one it changed)."""
        s, self._saved = self._saved, None
        if s is None or s["model"] is not sim.model:
            return
        m = sim.model
        m.light_diffuse[:], m.light_dir[:] = s["diffuse"], s["dir"]
        m.vis.headlight.ambient[:], m.vis.headlight.diffuse[:] = s["ambient"], s["head_diffuse"]

    def rgb(self, image: np.ndarray) -> np.ndarray:
        """A noisy uint8 copy of the rendered frame ``image`` (H, W, 3)."""
        x = np.asarray(image, np.float32) * self.gains.astype(np.float32)
        sigma = np.sqrt(self.cfg.noise_sigma ** 2 + self.cfg.shot_gain * np.maximum(x, 0.0))
        x = x + sigma * self._rng.standard_normal(x.shape).astype(np.float32)
        return np.clip(np.rint(x), 0, 255).astype(np.uint8)


def paint_objects(sim, colour: str) -> int:
    """A colour chart: every object's own-coloured geoms (not a sponge's scourer, a duck's beak or a
    car's cabin) painted the palette colour ``colour``, in the simulator's model. Returns how many
    geoms changed. For measuring how a colour is named on every shape (``bench_tamma_recognition
    --recolour``); ``sim.object_specs`` keep their own colours."""
    from tamma_lerobot.objects.shapes import COLOURS

    if colour not in COLOURS:
        raise ValueError(f"paint_objects: {colour!r} is not a palette colour; use one of {sorted(COLOURS)}")
    m, n = sim.model, 0
    for g, owner in enumerate(sim._geom_owner):
        spec = sim.object_specs.get(owner)
        if spec is not None and np.allclose(m.geom_rgba[g][:3], COLOURS[spec.colour], atol=0.02):
            m.geom_rgba[g][:3] = COLOURS[colour]
            n += 1
    return n


__all__ = ["Appearance", "AppearanceConfig", "paint_objects"]
