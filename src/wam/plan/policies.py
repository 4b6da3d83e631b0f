"""The decision policies of the closed-loop comparison, by name (paper Table V).

=====================  ==========================================================================
name                   decision
=====================  ==========================================================================
``diffusion-direct``   Diffusion-5 (with its Geometric-5 fallback); execute the first candidate D_0
``wam``                Diffusion-5 + world model: the largest predicted loaded volume, the five
                       candidates rasterised and predicted in one batch
``geometric-heuristic`` Geometric-5; execute the smallest ``J_geom``
``geometric-wm``       Geometric-5 ranked by the world model
``sac``                the deterministic SAC actor on the 231-D observation (no candidate set)
``wam-lookahead``      Diffusion-5 ranked by a depth-D search on the predicted terrain
                       (:mod:`wam.plan.lookahead`, beyond the paper); execute the first scoop
=====================  ==========================================================================

Every policy uses the one admissibility filter of :mod:`wam.plan.admissibility`. A decision reports
its per-stage seconds: ``proposal``, ``admissibility`` (planning + rules), ``rasterisation`` (the
world-model input maps of the candidates), ``inference`` (the world-model batch) and ``selection``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wam.errors import InputError
from wam.plan.admissibility import AdmissibilityConfig, DecisionState, config_for_env
from wam.plan.geometric import TARGET_FILL
from wam.plan.proposals import CandidateSet, DiffusionProposer, geometric_candidates
from wam.plan.protocol import PlannedScoop, PlanningEnv

__all__ = [
    "POLICY_NAMES",
    "POLICY_NEEDS",
    "STAGES",
    "Decision",
    "DiffusionDirectPolicy",
    "GeometricHeuristicPolicy",
    "GeometricWMPolicy",
    "SacPolicy",
    "WamPolicy",
    "WorldModelRanker",
    "make_policy",
    "register_policy",
]

STAGES: tuple[str, ...] = ("proposal", "admissibility", "rasterisation", "inference", "selection")


@dataclass
class Decision:
    """One executed choice.

    Attributes:
        action: The normalized action to execute ``(7,)``.
        index: Its index in the candidate set (0 for SAC).
        candidates: The candidate set (None for SAC).
        predicted_volume_m3: World-model loaded-volume predictions of the candidates, or None.
        timing: Seconds per stage of :data:`STAGES`.
    """

    action: np.ndarray
    index: int = 0
    candidates: CandidateSet | None = None
    predicted_volume_m3: np.ndarray | None = None
    timing: dict[str, float] = field(default_factory=dict)

    @property
    def source(self) -> str:
        return self.candidates.source if self.candidates is not None else "actor"


class WorldModelRanker:
    """Rasterise candidates and predict their loaded volume with a frozen world model in one batch.

    Args:
        world_model: A :class:`wam.train.checkpoint.WorldModel` (or anything with ``predict(inputs)``
            and ``config.roi_cells``).
        bucket: The bucket that rasterises the sweep (default: the environment's).
    """

    def __init__(self, world_model, *, bucket=None):
        from wam.geometry.roi import roi_spec

        self.world_model = world_model
        cells = getattr(getattr(world_model, "config", None), "roi_cells", None) or 50
        self.spec = roi_spec(int(cells))
        self.bucket = bucket

    def predict(self, env: PlanningEnv, plans: Sequence[PlannedScoop],
                timing: dict[str, float]) -> np.ndarray:
        """Predicted loaded volume [m^3] of each planned candidate ``(K,)``."""
        from wam.adapters.core import make_inputs_batch

        t0 = time.perf_counter()
        inputs = make_inputs_batch(env.terrain, [p.trajectory for p in plans], spec=self.spec,
                                   bucket=self.bucket or env.bucket)
        inputs["valid"] = inputs.pop("valid_pre")
        t1 = time.perf_counter()
        _, volume = self.world_model.predict(inputs)
        t2 = time.perf_counter()
        timing["rasterisation"] = timing.get("rasterisation", 0.0) + t1 - t0
        timing["inference"] = timing.get("inference", 0.0) + t2 - t1
        return np.asarray(volume, dtype=np.float64).reshape(-1)

    def choose(self, env: PlanningEnv, cs: CandidateSet) -> Decision:
        """The candidate of ``cs`` with the largest predicted loaded volume."""
        pred = self.predict(env, cs.plans, cs.timing)
        t0 = time.perf_counter()
        # Ties (and NaN predictions) fall to generation order: argmax returns the first maximum.
        index = int(np.argmax(np.nan_to_num(pred, nan=-np.inf)))
        return _finish(cs, index, pred, time.perf_counter() - t0)


def _finish(cs: CandidateSet, index: int, predicted: np.ndarray | None, t_sel: float) -> Decision:
    timing = {s: 0.0 for s in STAGES}
    timing.update(cs.timing)
    timing["selection"] = timing.get("selection", 0.0) + t_sel
    return Decision(np.asarray(cs.actions[index], dtype=np.float64), index, cs, predicted, timing)


class DiffusionDirectPolicy:
    """Execute the first accepted Diffusion-5 candidate (D_0)."""

    name = "diffusion-direct"

    def __init__(self, proposer: DiffusionProposer):
        self.proposer = proposer

    def decide(self, env: PlanningEnv, *, episode_seed: int,
               previous_action: np.ndarray | None = None) -> Decision:
        cs = self.proposer.propose(env, episode_seed=episode_seed, previous_action=previous_action)
        return _finish(cs, 0, None, 0.0)


class WamPolicy:
    """Diffusion-5 ranked by the world model: execute the largest predicted loaded volume."""

    name = "wam"

    def __init__(self, proposer: DiffusionProposer, ranker: WorldModelRanker):
        self.proposer, self.ranker = proposer, ranker

    def decide(self, env: PlanningEnv, *, episode_seed: int,
               previous_action: np.ndarray | None = None) -> Decision:
        cs = self.proposer.propose(env, episode_seed=episode_seed, previous_action=previous_action)
        return self.ranker.choose(env, cs)


class GeometricHeuristicPolicy:
    """Geometric-5, execute the candidate with the smallest ``J_geom``."""

    name = "geometric-heuristic"

    def __init__(self, *, config: AdmissibilityConfig | None = None, target_fill: float = TARGET_FILL):
        self.config = config or AdmissibilityConfig()
        self.target_fill = target_fill

    def candidates(self, env: PlanningEnv, *, episode_seed: int,
                   previous_action: np.ndarray | None) -> CandidateSet:
        return geometric_candidates(
            env,
            episode_seed=episode_seed,
            state=DecisionState.from_env(env),
            config=config_for_env(env, self.config),
            target_fill=self.target_fill,
            previous_action=previous_action,
            timing={"proposal": 0.0, "admissibility": 0.0},
        )

    def decide(self, env: PlanningEnv, *, episode_seed: int,
               previous_action: np.ndarray | None = None) -> Decision:
        cs = self.candidates(env, episode_seed=episode_seed, previous_action=previous_action)
        t0 = time.perf_counter()
        index = int(np.argmin(cs.j_geom))
        return _finish(cs, index, None, time.perf_counter() - t0)


class GeometricWMPolicy(GeometricHeuristicPolicy):
    """Geometric-5 ranked by the world model (the identical candidate set of the heuristic)."""

    name = "geometric-wm"

    def __init__(self, ranker: WorldModelRanker, **kw):
        super().__init__(**kw)
        self.ranker = ranker

    def decide(self, env: PlanningEnv, *, episode_seed: int,
               previous_action: np.ndarray | None = None) -> Decision:
        cs = self.candidates(env, episode_seed=episode_seed, previous_action=previous_action)
        return self.ranker.choose(env, cs)


class SacPolicy:
    """The deterministic SAC actor (see :mod:`wam.plan.sac`); its action is executed as it is."""

    name = "sac"

    def __init__(self, actor):
        self.actor = actor

    def decide(self, env: PlanningEnv, *, episode_seed: int,
               previous_action: np.ndarray | None = None) -> Decision:
        t0 = time.perf_counter()
        action = self.actor.act(env)
        timing = {s: 0.0 for s in STAGES}
        timing["proposal"] = time.perf_counter() - t0
        return Decision(np.asarray(action, dtype=np.float64), 0, None, None, timing)


# name -> factory(resources) where resources holds the loaded models.
_REGISTRY: dict[str, Callable[[dict], object]] = {}


def register_policy(name: str, factory: Callable[[dict], object]) -> None:
    """Register ``factory(resources) -> policy`` under ``name`` (resources: see :func:`make_policy`)."""
    _REGISTRY[name] = factory


def _need(res: dict, key: str, name: str):
    if res.get(key) is None:
        flag = {"proposal": "--proposal", "world_model": "--world-model", "sac": "--sac"}[key]
        raise InputError(f"policy {name!r} needs {flag} (a trained {key.replace('_', ' ')} run)")
    return res[key]


register_policy(
    "diffusion-direct",
    lambda r: DiffusionDirectPolicy(
        DiffusionProposer(_need(r, "proposal", "diffusion-direct"), config=r.get("config"))
    ),
)
register_policy(
    "wam",
    lambda r: WamPolicy(
        DiffusionProposer(_need(r, "proposal", "wam"), config=r.get("config")),
        WorldModelRanker(_need(r, "world_model", "wam")),
    ),
)
register_policy("geometric-heuristic", lambda r: GeometricHeuristicPolicy(config=r.get("config")))
register_policy(
    "geometric-wm",
    lambda r: GeometricWMPolicy(
        WorldModelRanker(_need(r, "world_model", "geometric-wm")), config=r.get("config")
    ),
)
register_policy("sac", lambda r: SacPolicy(_need(r, "sac", "sac")))


def _lookahead(r: dict):
    from wam.plan.lookahead import LookaheadPolicy

    return LookaheadPolicy(
        DiffusionProposer(_need(r, "proposal", "wam-lookahead"), config=r.get("config")),
        WorldModelRanker(_need(r, "world_model", "wam-lookahead")),
        config=r.get("lookahead"),
    )


register_policy("wam-lookahead", _lookahead)

POLICY_NAMES: tuple[str, ...] = (
    "diffusion-direct", "wam", "geometric-heuristic", "geometric-wm", "sac", "wam-lookahead",
)
# The trained models each built-in policy needs.
POLICY_NEEDS: dict[str, tuple[str, ...]] = {
    "diffusion-direct": ("proposal",),
    "wam": ("proposal", "world_model"),
    "geometric-heuristic": (),
    "geometric-wm": ("world_model",),
    "sac": ("sac",),
    "wam-lookahead": ("proposal", "world_model"),
}


def make_policy(
    name: str,
    *,
    proposal=None,
    world_model=None,
    sac=None,
    device: str = "auto",
    config: AdmissibilityConfig | None = None,
    lookahead=None,
):
    """Build the policy ``name``. ``proposal``, ``world_model`` and ``sac`` are loaded models or run
    directories (loaded here on ``device``); only those the policy needs are required. ``lookahead``
    is the :class:`wam.plan.lookahead.LookaheadConfig` of ``wam-lookahead`` (None: its defaults)."""
    if name not in _REGISTRY:
        raise InputError(f"unknown policy {name!r}: choose from {', '.join(_REGISTRY)}")
    needs = POLICY_NEEDS.get(name, ("proposal", "world_model", "sac"))
    proposal = proposal if "proposal" in needs else None
    world_model = world_model if "world_model" in needs else None
    sac = sac if "sac" in needs else None
    if isinstance(proposal, (str, Path)):
        from wam.plan.diffusion import ProposalModel

        proposal = ProposalModel.load(proposal, device=device)
    if isinstance(world_model, (str, Path)):
        from wam.train.onnx_predictor import load_world_model  # a run folder, or an ONNX export

        world_model = load_world_model(world_model, device=device)
    if isinstance(sac, (str, Path)):
        from wam.plan.sac import SacActor

        sac = SacActor.load(sac, device=device)
    return _REGISTRY[name]({"proposal": proposal, "world_model": world_model, "sac": sac, "config": config,
                            "lookahead": lookahead})
