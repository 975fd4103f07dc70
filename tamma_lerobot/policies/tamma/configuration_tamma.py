"""Configuration of the TaMMa policy (target-driven multi-subscene mobile manipulation) for LeRobot.

TaMMa is not trained end to end: ``lerobot-eval --policy.type=tamma`` runs it directly. Its
``select_action`` parses the instruction, queries the scene memory built from the episode's scan,
drives the base towards the coarse target while the target's subscene is refined ("moving while
optimising"), estimates the object's pose from depth, imagines the placement by editing the scene
memory, and executes the arm plan through the planners (policy card: ``policies/tamma/README.md``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode
from lerobot.configs.policies import PreTrainedConfig
from lerobot.optim.optimizers import AdamWConfig

from tamma_lerobot.robots.mobile_panda.geometry import BASE_LOCALISATION_SIGMA_DEG, BASE_LOCALISATION_SIGMA_M

WORLDS = ("perception", "oracle")
SEGMENTERS = ("classical", "unet", "open_vocab")
COMPLETERS = ("none", "classical", "shape_prior", "diffusion")
POSE_SOURCES = ("views", "memory")


@PreTrainedConfig.register_subclass("tamma")
@dataclass
class TammaConfig(PreTrainedConfig):
    """TaMMa policy configuration.

    What usually needs changing: ``depth_completion`` (off = the paper's "Ours*" ablation),
    ``refine_iters`` (CPU time vs. pose accuracy), ``concurrent`` (moving while optimising on/off,
    for the timing comparison), ``cache_dir``.

    Args:
        world: "perception" (default: everything from the scan and the wrist camera) or "oracle"
            (ground-truth poses read from the simulator, an UPPER BOUND only; needs
            ``--env.type=tamma_room`` with the simulator on the same rig).
        segmenter: "classical" (offline: support plane, clusters, colour and shape), "unet"
            (trained locally on simulator renders; ``segmenter_weights``) or "open_vocab" (a detector +
            segmenter from the local directory ``segmenter_weights``).
        depth_completion: "shape_prior" (mask-guided support plane + category prior, for transparent
            and reflective objects), "classical" (morphological hole filling), "diffusion" (a local
            Marigold-style checkpoint in ``completion_weights``) or "none".
        refine_iters: Gaussian refinement iterations of the target's subscene (fine stage).
        pose_source: where the fine pose's points come from. "views" (default): the subscene's
            completed scan depth within each view's instance mask, with holes the completion left
            filled from the refined memory's rendered depth; "memory": only the refined memory's
            depth rendered at the scan views (the paper's wording; at 60-100 iterations on CPU its
            depth is too soft for cube yaw: see docs/benchmarks.md, bench_tamma).
        fine_max_shift_m, fine_min_score: a fine pose more than ``fine_max_shift_m`` (table plane)
            from the object's coarse centre is kept only when its template fit scores at least
            ``fine_min_score``; otherwise the coarse pose stays (a basket's ICP can slide a wall's
            width onto the wrong wall: 5-10 cm off at scores 0.16-0.51 in bench_tamma's tidy-up
            rooms, whose coarse centres were within ~1 cm).
        imagine: estimate placement poses by editing the scene memory ("imagine before you do it");
            False places at the rule's pose computed from the destination's estimated pose.
        imagine_iters: fine-tune iterations of the edited subscene (paper: 150).
        imagine_window: fine-tune on the window around the edit in each reference view (the origin's
            hole, the object at its new place; ``perception.imagine.WINDOW_MARGIN`` around it);
            False: on the whole views, as the paper (the same loss on pixels the edit did not change).
        templates: the object shapes the robot plans with (``objects.categories``): "family" (the
            train split's typical instance of the category, fitted to the estimated size: category
            knowledge only) or "catalogue" (the simulated room's own shape nearest in size, an upper
            bound; the published table's setting).
        look: the closed loop: before the final approach of a grasp, and before a place on or into
            an object or a pour, the wrist camera looks at that object from where the base stands and
            its position is updated from the view (``perception.relook``); the episode report lists
            every look (``looks``) and how far it moved the pose. Off for ``world="oracle"``.
        search_looks: when the query finds nothing the instruction names, the wrist camera looks at
            up to this many parts of the tables that the scan did not show (behind a tall object, or
            where points fused into no instance: ``perception.search``) and the query is asked again
            with what those views add; the report's ``search`` says where it looked and what it
            found. 0: such a task ends at once.
        base_sigma_m, base_sigma_deg: the base's localisation accuracy (1 sigma per axis and in yaw;
            a Hermes-class lidar SLAM base: a few cm and 1-2 deg, see ``robots/mobile_panda``). They
            bound how far apart the scan's stations may place one object
            (``semantics.station_spread_m``): same-looking instances never seen apart and closer than
            that are fused into one, and a look searches that far around the belief. 0 and 0: the
            poses are taken as exact.
        concurrent: drive towards the coarse target while the subscene is refined (paper); False
            refines first, then drives (the sequential baseline).
        train_resolution: (width, height) at which the scene memory renders for optimisation.
        cache_dir: where scene memories built from scans are kept (keyed by the scan's content).
        scan_root: a scan recorded with ``--teleop.type=tamma_scanner`` (real robot); in the
            simulator the env provides the episode's scan.
        control_hz: the robot's control rate (one action per period).
        rerun_dir: write each episode's perception (memory, instances, tables, scan cameras, coarse and
            refined poses, imagined placement) to ``<rerun_dir>/<scan>.rrd`` for rerun.
        rig: the rig name the env/robot publishes the scan and base map on.
        verbose: log each stage.
    """

    world: str = "perception"
    segmenter: str = "classical"
    segmenter_weights: str | None = None
    depth_completion: str = "shape_prior"
    completion_weights: str | None = None
    refine_iters: int = 100
    pose_source: str = "views"
    fine_max_shift_m: float = 0.03
    fine_min_score: float = 0.6
    imagine: bool = True
    imagine_iters: int = 150
    imagine_window: bool = True
    templates: str = "catalogue"
    look: bool = True
    search_looks: int = 4
    base_sigma_m: float = BASE_LOCALISATION_SIGMA_M
    base_sigma_deg: float = BASE_LOCALISATION_SIGMA_DEG
    concurrent: bool = True
    train_resolution: tuple[int, int] = (160, 120)
    cache_dir: str = "~/.cache/tamma_lerobot/scene_memory"
    scan_root: str | None = None
    control_hz: float = 10.0
    rerun_dir: str | None = None
    rig: str = "default"
    verbose: bool = False

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {"VISUAL": NormalizationMode.IDENTITY, "STATE": NormalizationMode.IDENTITY,
                                 "ACTION": NormalizationMode.IDENTITY})

    def __post_init__(self):
        super().__post_init__()
        if self.world not in WORLDS:
            raise ValueError(f"policy.world={self.world!r}: use one of {WORLDS}")
        if self.segmenter not in SEGMENTERS:
            raise ValueError(f"policy.segmenter={self.segmenter!r}: use one of {SEGMENTERS}")
        if self.depth_completion not in COMPLETERS:
            raise ValueError(f"policy.depth_completion={self.depth_completion!r}: use one of {COMPLETERS}")
        if self.pose_source not in POSE_SOURCES:
            raise ValueError(f"policy.pose_source={self.pose_source!r}: use one of {POSE_SOURCES}")
        from tamma_lerobot.objects.categories import TEMPLATE_SOURCES

        if self.templates not in TEMPLATE_SOURCES:
            raise ValueError(f"policy.templates={self.templates!r}: use one of {TEMPLATE_SOURCES}")
        if self.refine_iters < 0 or self.imagine_iters < 0:
            raise ValueError("policy.refine_iters and policy.imagine_iters must be >= 0")
        if not (self.base_sigma_m >= 0 and self.base_sigma_deg >= 0):
            raise ValueError(f"policy.base_sigma_m={self.base_sigma_m} and policy.base_sigma_deg={self.base_sigma_deg} "
                             "must be >= 0 (the base's localisation accuracy, 1 sigma)")
        if self.fine_max_shift_m < 0 or not 0.0 <= self.fine_min_score <= 1.0:
            raise ValueError(f"policy.fine_max_shift_m={self.fine_max_shift_m} must be >= 0 and "
                             f"policy.fine_min_score={self.fine_min_score} within [0, 1]")

    def validate_features(self) -> None:
        need = ("observation.state",)
        missing = [k for k in need if k not in self.input_features]
        if self.input_features and missing:
            raise ValueError(f"tamma needs {missing} (arm joints, gripper, base pose): use --env.type=tamma_room "
                             "or the tamma_mobile_panda robot")

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(lr=0.0)  # nothing to train: TaMMa optimises its scene memory at run time

    def get_scheduler_preset(self):
        return None

    @property
    def station_spread_m(self) -> float:
        """How far apart two scan stations may place one object (``semantics.station_spread_m`` of
        ``base_sigma_m`` and ``base_sigma_deg``)."""
        from tamma_lerobot.perception.semantics import station_spread_m

        return station_spread_m(self.base_sigma_m, self.base_sigma_deg)

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None
