"""Look-ahead scoop selection on the world model's predicted terrain change (beyond the paper).

The greedy WAM policy ranks a decision's candidates by predicted loaded volume only. ``wam-lookahead``
also uses the predicted delta_h: for a candidate it resamples the predicted change from the ROI frame
back onto the world grid (:func:`wam.geometry.roi.resample_to_world`), adds it to a copy of the
terrain, proposes again on that predicted terrain and predicts those candidates, down to depth D.
A sequence ``a_0 .. a_{D-1}`` scores

    J = sum_d gamma^d V_hat_d + gamma^D (w_access A(T_D) + w_height H(T_D))

with ``V_hat_d`` the predicted loads, ``A`` the material within ``reach_m`` of the last cutting start
(where the next entries begin: the face anchor follows it), capped at one bucket capacity, and ``H``
the highest remaining pile cell [m]. At each predicted terrain only the ``width`` candidates of largest
predicted load are expanded (the root's too); a candidate's value is its load plus the discounted best
value below it. Only the first scoop of the best sequence is executed (receding horizon). Depth 1
imagines no terrain and is the greedy WAM ranking.

All candidates of one depth level are predicted in one world-model call. A decision's ``selection``
time includes applying the predicted changes and the terminal values. Planning on a predicted
terrain uses the shared scoop-path geometry (:mod:`wam.geometry.scoop_path`) from the environment's face
anchor (``anchor_xy``, optional on a :class:`~wam.plan.protocol.PlanningEnv`), advanced like a pile
domain advances it: to the cutting start of a scoop that met the face.

:func:`compounding_error` measures how far the predicted terrain drifts from the simulated one after
1, 2, 3 scoops: it says how deep a look-ahead the world model supports.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from wam.errors import InputError
from wam.geometry.admissibility import AdmissibilityConfig as _GeometryAdmissibility
from wam.geometry.admissibility import DecisionState
from wam.geometry.bucket import Bucket
from wam.geometry.grid import HeightGrid
from wam.geometry.roi import resample_to_world, roi_frames_for
from wam.geometry.scoop_path import (
    DEFAULT_CONFIG,
    ScoopPathConfig,
)
from wam.geometry.scoop_plan import ScoopPlan, plan_scoops
from wam.plan.admissibility import AdmissibilityConfig, config_for_env
from wam.plan.geometric import TARGET_FILL
from wam.plan.policies import STAGES, Decision, WorldModelRanker
from wam.plan.proposals import CandidateSet, DiffusionProposer, geometric_candidates
from wam.plan.protocol import PlanningEnv

__all__ = [
    "EXPANSIONS",
    "LookaheadConfig",
    "LookaheadPolicy",
    "PredictedEnv",
    "compounding_error",
    "compounding_table",
    "terminal_value",
]

EXPANSIONS: tuple[str, ...] = ("geometric", "diffusion")
_LOW_VOLUME_M3 = _GeometryAdmissibility().low_volume_m3


@dataclass(frozen=True)
class LookaheadConfig:
    """Options of the look-ahead search (defaults: see docs/planning.md, "Look-ahead").

    Attributes:
        depth: Scoops per scored sequence D (1 = greedy WAM ranking; 2-3 look ahead).
        width: Candidates expanded per predicted terrain W (those of largest predicted load).
        discount: gamma, weight of the load one scoop later, in (0, 1].
        access_weight: w_access, per m^3 of material within ``reach_m`` of the last cutting start.
        height_weight: w_height, per m of the highest remaining pile cell (negative: prefer lower piles).
        reach_m: Radius of the accessible-material disc [m].
        expand_with: Proposals on predicted terrain: ``"geometric"`` (Geometric-5, cheap) or
            ``"diffusion"`` (the root's Diffusion-5 proposer).
    """

    depth: int = 2
    width: int = 2
    discount: float = 0.9
    access_weight: float = 0.1
    height_weight: float = 0.0
    reach_m: float = 3.0
    expand_with: str = "geometric"

    def __post_init__(self):
        if int(self.depth) != self.depth or not 1 <= self.depth <= 4:
            raise InputError(f"look-ahead depth must be an integer in 1..4, got {self.depth}")
        if int(self.width) != self.width or not 1 <= self.width <= 16:
            raise InputError(f"look-ahead width must be an integer in 1..16, got {self.width}")
        if not 0.0 < self.discount <= 1.0:
            raise InputError(f"look-ahead discount must be in (0, 1], got {self.discount}")
        for name in ("access_weight", "height_weight"):
            if not np.isfinite(getattr(self, name)):
                raise InputError(f"look-ahead {name} must be finite, got {getattr(self, name)}")
        if not self.reach_m > 0:
            raise InputError(f"look-ahead reach_m must be positive, got {self.reach_m}")
        if self.expand_with not in EXPANSIONS:
            raise InputError(f"look-ahead expand_with must be one of {', '.join(EXPANSIONS)}, got "
                             f"{self.expand_with!r}")

    @classmethod
    def parse(cls, text: str | None) -> LookaheadConfig:
        """Options from ``"depth=3,width=2,discount=0.95"`` (the command-line form; omitted keys keep
        their defaults)."""
        from dataclasses import fields

        types = {f.name: f.type for f in fields(cls)}
        kw: dict[str, object] = {}
        for item in filter(None, (p.strip() for p in (text or "").split(","))):
            key, sep, value = item.partition("=")
            key = key.strip().replace("-", "_")
            if not sep or key not in types:
                raise InputError(f"look-ahead option {item!r}: expected key=value with key one of "
                                 f"{', '.join(types)}")
            conv = {"int": int, "float": float}.get(str(types[key]), str)
            try:
                kw[key] = conv(value.strip())
            except ValueError as err:
                raise InputError(f"look-ahead option {item!r}: {err}") from err
        return cls(**kw)


class PredictedEnv:
    """A :class:`~wam.plan.protocol.PlanningEnv` on a predicted terrain: plans, never steps.

    Args:
        terrain: The (predicted) world terrain.
        bucket: The bucket.
        capacity_m3: Bucket capacity C [m^3].
        remaining_ratio: rho on this terrain [-].
        anchor_xy: The face anchor the scoop paths start from [m].
        scoop_index, prev_entry_xy, low_volume_streak: The decision state.
        path_config: The scoop-path constants.
        initial_volume_m3: The pile's initial volume (to advance rho by a predicted load) [m^3].
    """

    max_scoops = 1 << 30  # a predicted decision is never the last one: it is never stepped

    def __init__(self, terrain: HeightGrid, *, bucket: Bucket, capacity_m3: float, remaining_ratio: float,
                 anchor_xy: np.ndarray, scoop_index: int, prev_entry_xy, low_volume_streak: int,
                 path_config: ScoopPathConfig = DEFAULT_CONFIG, initial_volume_m3: float):
        self._terrain = terrain
        self.bucket = bucket
        self.capacity_m3 = float(capacity_m3)
        self.remaining_ratio = float(remaining_ratio)
        self.anchor_xy = np.asarray(anchor_xy, dtype=np.float64).copy()
        self.scoop_index = int(scoop_index)
        self.prev_entry_xy = prev_entry_xy
        self.low_volume_streak = int(low_volume_streak)
        self.path_config = path_config
        self.initial_volume_m3 = float(initial_volume_m3)

    @classmethod
    def of(cls, env: PlanningEnv) -> PredictedEnv:
        """The environment's current decision as a :class:`PredictedEnv` (same terrain and state)."""
        anchor = getattr(env, "anchor_xy", None)
        if anchor is None:
            raise InputError(f"look-ahead needs the environment's face anchor: {type(env).__name__} has no "
                             "anchor_xy")
        terrain = env.terrain
        rho = float(env.remaining_ratio)
        volume = float(np.nansum(terrain.z)) * terrain.resolution_m ** 2
        v0 = getattr(env, "initial_volume_m3", None)
        v0 = float(v0) if v0 is not None else volume / max(rho, 1e-9)
        state = DecisionState.from_env(env)
        return cls(terrain, bucket=env.bucket, capacity_m3=env.capacity_m3, remaining_ratio=rho,
                   anchor_xy=anchor, scoop_index=state.scoop_index, prev_entry_xy=state.prev_entry_xy,
                   low_volume_streak=state.low_volume_streak,
                   path_config=getattr(env, "path_config", DEFAULT_CONFIG), initial_volume_m3=v0)

    @property
    def terrain(self) -> HeightGrid:
        return self._terrain

    @property
    def heights(self) -> np.ndarray:
        return self._terrain.z

    @property
    def done(self) -> bool:
        return False

    @property
    def success(self) -> bool:
        return False

    def reset(self) -> HeightGrid:
        return self._terrain

    def plan_batch(self, actions: np.ndarray) -> list[ScoopPlan]:
        """Plans of N normalized actions ``(N, 7)`` on the predicted terrain (no side effects)."""
        return plan_scoops(self._terrain, actions, anchor_xy=self.anchor_xy, bucket=self.bucket,
                           capacity_m3=self.capacity_m3, state=DecisionState.from_env(self),
                           config=self.path_config)

    def step(self, action: np.ndarray):
        raise RuntimeError("a predicted terrain is planned on, never dug")

    def after(self, plan, delta_world: np.ndarray, volume_m3: float) -> PredictedEnv:
        """The predicted decision after ``plan``: terrain + ``delta_world`` (NaN = no change), rho less
        the predicted load, the anchor at the cutting start of a scoop that met the face."""
        z = self._terrain.z + np.nan_to_num(delta_world, nan=0.0)
        np.maximum(z, 0.0, out=z)  # the ground at z = 0 is not dug
        terrain = HeightGrid(z, self._terrain.x0_m, self._terrain.y0_m, self._terrain.resolution_m)
        volume = max(float(volume_m3), 0.0)
        met_face = getattr(plan, "face_found", True)
        anchor = np.asarray(plan.b_xy, dtype=np.float64) if met_face else self.anchor_xy
        return PredictedEnv(
            terrain, bucket=self.bucket, capacity_m3=self.capacity_m3,
            remaining_ratio=self.remaining_ratio - volume / self.initial_volume_m3, anchor_xy=anchor,
            scoop_index=self.scoop_index + 1, prev_entry_xy=(float(plan.e_xy[0]), float(plan.e_xy[1])),
            low_volume_streak=self.low_volume_streak + 1 if volume < _LOW_VOLUME_M3 else 0,
            path_config=self.path_config, initial_volume_m3=self.initial_volume_m3,
        )


def terminal_value(env: PredictedEnv, last_plan, config: LookaheadConfig) -> float:
    """``w_access A + w_height H`` of a predicted terrain (see the module docstring) [m^3-equivalent]."""
    value = 0.0
    z = env.terrain.z
    if config.access_weight:
        g = env.terrain
        xs = g.x0_m + (np.arange(z.shape[0]) + 0.5) * g.resolution_m
        ys = g.y0_m + (np.arange(z.shape[1]) + 0.5) * g.resolution_m
        bx, by = float(last_plan.b_xy[0]), float(last_plan.b_xy[1])
        near_x = np.abs(xs - bx) <= config.reach_m
        near_y = np.abs(ys - by) <= config.reach_m
        sub = z[np.ix_(near_x, near_y)]
        d2 = (xs[near_x, None] - bx) ** 2 + (ys[None, near_y] - by) ** 2
        access = float(np.nansum(np.where(d2 <= config.reach_m ** 2, sub, 0.0))) * g.resolution_m ** 2
        value += config.access_weight * min(access, env.capacity_m3)
    if config.height_weight:
        value += config.height_weight * float(np.nanmax(z))
    return value


@dataclass
class _Node:
    env: PredictedEnv
    cs: CandidateSet | None = None
    volume: np.ndarray | None = None
    delta_h: np.ndarray | None = None
    frames: list | None = None
    children: dict[int, _Node] = field(default_factory=dict)
    leaf_value: dict[int, float] = field(default_factory=dict)


class LookaheadPolicy:
    """Diffusion-5 (root) ranked by a depth-D look-ahead on the world model's predicted terrain.

    Args:
        proposer: The root's Diffusion-5 proposer (None: Geometric-5 at the root too).
        ranker: The :class:`~wam.plan.policies.WorldModelRanker` (world model and ROI).
        config: The search options.
        admissibility: Thresholds of the Geometric-5 expansions.
        target_fill: g* of the Geometric-5 expansions.
    """

    name = "wam-lookahead"

    def __init__(self, proposer: DiffusionProposer | None, ranker: WorldModelRanker, *,
                 config: LookaheadConfig | None = None, admissibility: AdmissibilityConfig | None = None,
                 target_fill: float = TARGET_FILL):
        self.proposer = proposer
        self.ranker = ranker
        self.config = config or LookaheadConfig()
        if admissibility is None:
            admissibility = proposer.config if proposer is not None else AdmissibilityConfig()
        self.admissibility = admissibility
        self.target_fill = target_fill

    # ---- proposals ---------------------------------------------------------------------------
    def _propose(self, env, *, root: bool, episode_seed: int, previous_action, timing) -> CandidateSet:
        if self.proposer is not None and (root or self.config.expand_with == "diffusion"):
            cs = self.proposer.propose(env, episode_seed=episode_seed, previous_action=previous_action)
        else:
            cs = geometric_candidates(env, episode_seed=episode_seed, state=DecisionState.from_env(env),
                                      config=config_for_env(env, self.admissibility),
                                      target_fill=self.target_fill, previous_action=previous_action,
                                      timing={"proposal": 0.0, "admissibility": 0.0})
        for k, v in cs.timing.items():
            timing[k] = timing.get(k, 0.0) + v
        return cs

    # ---- one world-model call per depth level ---------------------------------------------------
    def _predict_level(self, nodes: Sequence[_Node], timing: dict[str, float]) -> None:
        """Rasterise every node's candidates on its own terrain and predict them all in one batch."""
        from wam.adapters.core import make_inputs_batch

        t0 = time.perf_counter()
        parts, sizes = [], []
        for n in nodes:
            trajs = [p.trajectory for p in n.cs.plans]
            bucket = self.ranker.bucket or n.env.bucket
            n.frames = roi_frames_for(trajs, bucket, self.ranker.spec)
            parts.append(make_inputs_batch(n.env.terrain, trajs, spec=self.ranker.spec, bucket=bucket,
                                           frames=n.frames))
            sizes.append(len(trajs))
        inputs = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        inputs["valid"] = inputs.pop("valid_pre")
        t1 = time.perf_counter()
        dh, vol = self.ranker.world_model.predict(inputs)
        t2 = time.perf_counter()
        timing["rasterisation"] = timing.get("rasterisation", 0.0) + t1 - t0
        timing["inference"] = timing.get("inference", 0.0) + t2 - t1
        vol = np.asarray(vol, dtype=np.float64).reshape(-1)
        start = 0
        for n, k in zip(nodes, sizes, strict=True):
            n.volume, n.delta_h = vol[start:start + k], np.asarray(dh[start:start + k])
            start += k

    def _expand(self, node: _Node, k: int) -> PredictedEnv:
        delta = resample_to_world(node.delta_h[k], node.frames[k], self.ranker.spec, node.env.terrain)
        return node.env.after(node.cs.plans[k], delta, float(node.volume[k]))

    def _top(self, node: _Node) -> list[int]:
        # Largest predicted loads first; ties (and NaN) fall to generation order, as in the greedy ranker.
        v = np.nan_to_num(node.volume, nan=-np.inf)
        return [int(i) for i in np.argsort(-v, kind="stable")[: self.config.width]]

    def _value(self, node: _Node) -> np.ndarray:
        """Q of each of ``node``'s candidates (-inf where not expanded)."""
        g = self.config.discount
        q = np.full(len(node.cs), -np.inf)
        for k in range(len(node.cs)):
            if k in node.children:
                below = node.children[k]
                best = self._value(below).max() if below.cs is not None and len(below.cs) else 0.0
                q[k] = float(node.volume[k]) + g * best
            elif k in node.leaf_value:
                q[k] = float(node.volume[k]) + g * node.leaf_value[k]
        return q

    def decide(self, env: PlanningEnv, *, episode_seed: int,
               previous_action: np.ndarray | None = None) -> Decision:
        cfg = self.config
        timing = {s: 0.0 for s in STAGES}
        root = _Node(PredictedEnv.of(env) if cfg.depth > 1 else env)
        root.cs = self._propose(env, root=True, episode_seed=episode_seed, previous_action=previous_action,
                                timing=timing)
        self._predict_level([root], timing)
        t_sel = 0.0
        if cfg.depth == 1:
            t0 = time.perf_counter()
            index = int(np.argmax(np.nan_to_num(root.volume, nan=-np.inf)))
            t_sel = time.perf_counter() - t0
        else:
            level = [root]
            for d in range(1, cfg.depth + 1):
                t0 = time.perf_counter()
                nxt = []
                for n in level:
                    for k in self._top(n):
                        child_env = self._expand(n, k)
                        if d == cfg.depth:
                            n.leaf_value[k] = terminal_value(child_env, n.cs.plans[k], cfg)
                        else:
                            n.children[k] = _Node(child_env)
                            nxt.append((n.children[k], n.cs.actions[k]))
                t_sel += time.perf_counter() - t0
                if not nxt:
                    break
                for child, prev in nxt:
                    child.cs = self._propose(child.env, root=False, episode_seed=episode_seed,
                                             previous_action=prev, timing=timing)
                level = [c for c, _ in nxt if len(c.cs)]
                if level:
                    self._predict_level(level, timing)
            t0 = time.perf_counter()
            index = int(np.argmax(np.nan_to_num(self._value(root), nan=-np.inf)))
            t_sel += time.perf_counter() - t0
        timing["selection"] += t_sel
        return Decision(np.asarray(root.cs.actions[index], dtype=np.float64), index, root.cs,
                        np.asarray(root.volume), timing)


def compounding_error(
    env: PlanningEnv,
    world_model,
    *,
    episode_seed: int,
    horizon: int = 3,
    starts: int = 4,
    spacing: int = 3,
    change_threshold_m: float = 0.02,
    config: AdmissibilityConfig | None = None,
) -> list[dict]:
    """Predicted vs simulated terrain after 1..``horizon`` scoops of the same actions.

    From ``starts`` decisions ``spacing`` scoops apart, the Geometric-5 heuristic picks the next
    ``horizon`` scoops on the simulated pile; the world model predicts the same actions in a chain,
    each planned on its own predicted terrain (as the look-ahead does). Per start and step k it
    returns the MAE of the cumulative terrain change on the cells either changed by more than
    ``change_threshold_m`` [m] (and, on the same cells, that of predicting no change), the IoU of
    those two changed-cell sets, and the predicted and simulated loads [m^3]. The windows follow
    each other on one episode: ``env`` is dug on.
    """
    from wam.plan.policies import GeometricHeuristicPolicy

    heuristic = GeometricHeuristicPolicy(config=config)
    ranker = WorldModelRanker(world_model)
    la = LookaheadPolicy(None, ranker)
    rows: list[dict] = []
    previous = None
    for s in range(starts):
        if s:
            for _ in range(spacing):
                if env.done:
                    break
                d = heuristic.decide(env, episode_seed=episode_seed, previous_action=previous)
                env.step(d.action)
                previous = d.action
        if env.done:
            break
        z0 = np.array(env.terrain.z, dtype=np.float64)
        predicted = PredictedEnv.of(env)
        for k in range(1, horizon + 1):
            if env.done:
                break
            d = heuristic.decide(env, episode_seed=episode_seed, previous_action=previous)
            previous = d.action
            outcome = env.step(d.action)
            node = _Node(predicted)
            plans = predicted.plan_batch(d.action[None])
            node.cs = CandidateSet(d.action[None], plans, "heuristic")
            la._predict_level([node], {})
            predicted = la._expand(node, 0)
            true_change = np.asarray(env.terrain.z) - z0
            pred_change = predicted.terrain.z - z0
            t_mask = np.abs(true_change) > change_threshold_m
            p_mask = np.abs(pred_change) > change_threshold_m
            union = t_mask | p_mask
            rows.append({
                "start": s, "scoops": k,
                "mae_m": float(np.abs(pred_change - true_change)[union].mean()) if union.any() else 0.0,
                # The no-change baseline on the same cells: what the model's prediction must beat.
                "no_change_mae_m": float(np.abs(true_change)[union].mean()) if union.any() else 0.0,
                "iou": float((t_mask & p_mask).sum() / union.sum()) if union.any() else 1.0,
                "predicted_load_m3": float(node.volume[0]),
                "simulated_load_m3": float(outcome.volume_m3),
            })
    return rows


def compounding_table(rows: Sequence[dict]) -> list[dict]:
    """Per scoop count k: windows, mean terrain-change MAE [m] (model and no-change baseline), mean
    changed-cell IoU and the mean
    absolute load error [m^3] of :func:`compounding_error` rows (of any number of episodes)."""
    out = []
    for k in sorted({int(r["scoops"]) for r in rows}):
        rs = [r for r in rows if int(r["scoops"]) == k]
        out.append({
            "scoops": k,
            "windows": len(rs),
            "mae_m": float(np.mean([r["mae_m"] for r in rs])),
            "no_change_mae_m": float(np.mean([r["no_change_mae_m"] for r in rs])),
            "iou": float(np.mean([r["iou"] for r in rs])),
            "load_mae_m3": float(np.mean([abs(r["predicted_load_m3"] - r["simulated_load_m3"]) for r in rs])),
        })
    return out
