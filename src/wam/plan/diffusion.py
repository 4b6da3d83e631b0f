"""The conditional DDPM over the normalized 7-D scoop action (paper: "Diffusion Action Proposal").

The model predicts the noise ``eps`` added to an action ``a_0`` in ``[-1, 1]^7`` given the diffusion
index ``k``, the terrain (height and surface normals, through a convolutional encoder) and
``c_t = [rho_t, g_t]`` (remaining-volume ratio and desired bucket-fill fraction). It is trained with
diffusers' :class:`~diffusers.DDPMScheduler` (cosine schedule ``squaredcos_cap_v2``, ``T = 50``,
epsilon prediction, ``k`` uniform in ``0..T-1``) and sampled with the full 50-step ancestral reverse
process from ``N(0, I_7)``.

The terrain it sees is the whole workspace: the 300 x 300 MinSlope height map averaged to 60 x 60
cells of 1 m (the proposal has to know where the pile is before any action, so it cannot use a
candidate's ROI). Surface normals are computed from that height inside the network, so training and
evaluation derive them identically.

Training (:func:`train_proposal`) has two stages over five loaded-volume strata of the fill fraction
``V / C`` (edges 0.2, 0.4, 0.6, 0.8):

- coverage pretraining: episode-balanced sampling (every episode equally likely) with loss weights
  inversely proportional to the stratum frequency, so common intermediate scoops do not dominate;
- productive fine-tuning: every stratum is still sampled, but the sampling probability of stratum s is
  multiplied by ``boost ** s`` (higher-volume scoops more often).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from wam.errors import InputError, StoreError
from wam.geometry.action import ACTION_DIM
from wam.schemas.atomic_store import atomic_write, atomic_write_text

__all__ = [
    "CONDITION_CELLS",
    "STRATUM_EDGES",
    "Conditioning",
    "DiffusionConfig",
    "ProposalData",
    "ProposalModel",
    "ProposalTrainConfig",
    "downsample_height",
    "strata",
    "train_proposal",
]

CONDITION_CELLS = 60  # cells per side of the proposal model's terrain input (1 m over Omega)
CONDITION_EXTENT_M = 60.0
STRATUM_EDGES = (0.2, 0.4, 0.6, 0.8)  # fill-fraction edges of the five loaded-volume strata
N_STRATA = len(STRATUM_EDGES) + 1
CHECKPOINT_WEIGHTS = "proposal.safetensors"
CHECKPOINT_CONFIG = "proposal.json"


def downsample_height(z: np.ndarray, *, cells: int = CONDITION_CELLS) -> np.ndarray:
    """Average ``(..., n, n)`` heights [m] to ``(..., cells, cells)``; ``n`` must be a multiple of ``cells``.

    NaN cells (no data) are left out of each average; a block with no data at all stays NaN.
    """
    z = np.asarray(z, dtype=np.float32)
    n = z.shape[-1]
    if z.shape[-2] != n or n % cells:
        raise ValueError(
            f"height must be square with a side that is a multiple of {cells}, got {z.shape[-2:]}"
        )
    f = n // cells
    blocks = z.reshape(*z.shape[:-2], cells, f, cells, f)
    if np.isnan(blocks).any():
        with np.errstate(invalid="ignore"), __import__("warnings").catch_warnings():
            __import__("warnings").simplefilter("ignore", RuntimeWarning)
            return np.nanmean(blocks, axis=(-3, -1)).astype(np.float32)
    return blocks.mean(axis=(-3, -1), dtype=np.float32)


def strata(fill: np.ndarray) -> np.ndarray:
    """Loaded-volume stratum 0..4 of each fill fraction ``V / C`` (0: empty ... 4: full)."""
    return np.searchsorted(np.asarray(STRATUM_EDGES), np.asarray(fill, dtype=np.float64), side="right")


@dataclass(frozen=True)
class DiffusionConfig:
    """Architecture and schedule of the proposal DDPM.

    Attributes:
        num_train_timesteps: T, the number of diffusion steps.
        beta_schedule: diffusers' beta schedule name ("squaredcos_cap_v2" is the cosine schedule).
        hidden: Width of the noise-prediction MLP.
        blocks: Residual blocks of the MLP.
        time_dim: Size of the sinusoidal diffusion-index embedding.
        terrain_dim: Size of the terrain encoder's output feature.
        cells: Side of the terrain input in cells.
        height_mean_m, height_std_m: Normalization of the terrain height (training split).
        capacity_m3: Bucket capacity C used to turn volumes into fill fractions [m^3].
    """

    num_train_timesteps: int = 50
    beta_schedule: str = "squaredcos_cap_v2"
    hidden: int = 128
    blocks: int = 2
    time_dim: int = 64
    terrain_dim: int = 128
    cells: int = CONDITION_CELLS
    height_mean_m: float = 0.0
    height_std_m: float = 1.0
    capacity_m3: float = 6.0


def _torch():
    import torch

    return torch


def _scheduler(cfg: DiffusionConfig):
    from diffusers import DDPMScheduler

    return DDPMScheduler(
        num_train_timesteps=cfg.num_train_timesteps,
        beta_schedule=cfg.beta_schedule,
        prediction_type="epsilon",
        variance_type="fixed_small",
        clip_sample=True,
        clip_sample_range=1.0,
    )


class Conditioning:
    """The per-step conditioning of one decision: block shifts ``(blocks, T, hidden)`` on the model's
    device, and the same as ``per_step[k] = [(1, hidden) per block]`` views for the sampling loop."""

    def __init__(self, tensor):
        self.tensor = tensor
        self.per_step = [
            [tensor[b, k : k + 1] for b in range(tensor.shape[0])] for k in range(tensor.shape[1])
        ]


class ProposalModel:
    """A trained proposal DDPM with a fast, exact ancestral sampler.

    The sampler reproduces ``DDPMScheduler.step`` (fixed-small variance, predicted ``a_0`` clipped to
    ``[-1, 1]``) with its coefficients precomputed, and evaluates the terrain encoder and the
    conditioning of every diffusion index once per decision, so one step costs only the MLP on the
    batch of proposals.
    """

    def __init__(self, config: DiffusionConfig, *, device: str = "cpu", net=None):
        torch = _torch()
        self.config = config
        from wam.train.device import get_device

        self.device = get_device(device)
        from wam.plan.proposal_net import ProposalNet

        self.net = (net if net is not None else ProposalNet(config)).to(self.device).eval()
        sched = _scheduler(config)
        self.scheduler = sched
        a_bar = sched.alphas_cumprod.to(torch.float64)
        a_prev = torch.cat([torch.ones(1, dtype=torch.float64), a_bar[:-1]])
        beta = 1.0 - a_bar / a_prev
        alpha = 1.0 - beta
        var = torch.clamp((1.0 - a_prev) / (1.0 - a_bar) * beta, min=1e-20)
        var[0] = 0.0  # no noise is added on the last step (k = 0)
        coeff = torch.stack(
            [
                1.0 / a_bar.sqrt(),  # x0 = (x - sqrt(1 - a_bar) eps) / sqrt(a_bar)
                (1.0 - a_bar).sqrt(),
                a_prev.sqrt() * beta / (1.0 - a_bar),  # posterior-mean coefficient of x0
                alpha.sqrt() * (1.0 - a_prev) / (1.0 - a_bar),  # ... and of x_k
                var.sqrt(),
            ],
            dim=1,
        )
        self._coeff_list = [tuple(float(v) for v in row) for row in coeff]  # (T, 5) as Python floats
        self.use_cuda_graph = True
        self._graphs: dict[int, object] = {}  # batch size -> StaticGraph
        self.meta: dict = {}

    # -- persistence ------------------------------------------------------------------------------
    def save(self, run_dir: str | Path, *, meta: dict | None = None) -> Path:
        from safetensors.torch import save

        run_dir = Path(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        state = {k: v.detach().cpu().contiguous() for k, v in self.net.state_dict().items()}
        atomic_write(run_dir / CHECKPOINT_WEIGHTS, lambda f: f.write(save(state)))
        payload = {"config": asdict(self.config), "meta": meta if meta is not None else self.meta}
        atomic_write_text(run_dir / CHECKPOINT_CONFIG, json.dumps(payload, indent=2))
        return run_dir

    @classmethod
    def load(cls, run_dir: str | Path, *, device: str = "auto") -> ProposalModel:
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        from wam.release.fetch import resolve_artefact

        run_dir = resolve_artefact(run_dir, what="proposal-model run")  # a folder, or a released name
        cfg_path, w_path = run_dir / CHECKPOINT_CONFIG, run_dir / CHECKPOINT_WEIGHTS
        if not cfg_path.is_file() or not w_path.is_file():
            raise InputError(
                f"{run_dir}: not a proposal-model run (needs {CHECKPOINT_CONFIG} and {CHECKPOINT_WEIGHTS})"
            )
        try:
            payload = json.loads(cfg_path.read_text())
            cfg = DiffusionConfig(**payload["config"])
            model = cls(cfg, device=device)
            model.net.load_state_dict(load_file(str(w_path)))
        except (KeyError, TypeError, ValueError, RuntimeError, SafetensorError) as err:
            raise InputError(f"{run_dir}: cannot load the proposal model: {err}") from err
        model.net.to(model.device).eval()
        model.meta = payload.get("meta", {})
        return model

    # -- sampling ---------------------------------------------------------------------------------
    def prepare_height(self, height_m: np.ndarray) -> np.ndarray:
        """Workspace heights (300 x 300 or already ``cells`` x ``cells``) [m] -> the model's input grid."""
        z = np.asarray(height_m, dtype=np.float32)
        if z.shape[-1] != self.config.cells:
            z = downsample_height(z, cells=self.config.cells)
        return z

    def condition(self, height_m: np.ndarray, rho: float, fill: float) -> Conditioning:
        """Precompute the per-step conditioning of one decision (terrain, rho_t, g_t) for :meth:`sample`."""
        torch = _torch()
        with torch.inference_mode():
            z = torch.as_tensor(self.prepare_height(height_m), device=self.device).reshape(
                1, self.config.cells, self.config.cells
            )
            feat = self.net.encoder(z)
            T = self.config.num_train_timesteps
            c = torch.tensor([[rho, fill]], dtype=torch.float32, device=self.device).expand(T, 2)
            k = torch.arange(T, device=self.device)
            shifts = torch.stack(self.net.context(k, feat.expand(T, -1), c), dim=0)  # (blocks, T, hidden)
            return Conditioning(shifts)

    def draw_noise(self, n: int, *, generator):
        """The noise of one round ``(T + 1, n, 7)``: the initial ``a_T`` first, then the noise of the
        steps ``k = T-1 .. 1`` (none for ``k = 0``; the last row stays zero), drawn one ``(n, 7)`` block at
        a time in the order ``DDPMScheduler.step`` would draw it."""
        torch = _torch()
        T = self.config.num_train_timesteps
        noise = torch.zeros((T + 1, n, ACTION_DIM), dtype=torch.float32)
        for i in range(T):
            noise[i] = torch.randn((n, ACTION_DIM), generator=generator, dtype=torch.float32)
        return noise

    def _reverse(self, noise, per_step):
        """The 50 ancestral steps from ``noise[0]``; ``per_step[k]`` the block shifts of index k."""
        torch = _torch()
        coeff = self._coeff_list
        x = noise[0]
        for step, k in enumerate(range(self.config.num_train_timesteps - 1, -1, -1)):
            eps = self.net.eps_from_context(x, per_step[k])
            c_inv, c_eps, c_x0, c_xk, c_sig = coeff[k]
            # Python-float coefficients and fused ops: one step is the MLP plus four small kernels.
            x0 = torch.add(x, eps, alpha=-c_eps).mul_(c_inv).clamp_(-1.0, 1.0)
            x = torch.add(x0.mul_(c_x0), x, alpha=c_xk)
            if c_sig > 0.0:
                x.add_(noise[step + 1], alpha=c_sig)
        return x.clamp_(-1.0, 1.0)

    def sample(self, conditioning: Conditioning, n: int, *, generator) -> np.ndarray:
        """Draw ``n`` proposals ``(n, 7)`` by the full ancestral reverse process, clipped to ``[-1, 1]``.

        ``generator`` (a CPU ``torch.Generator``, see :mod:`wam.plan.seeding`) draws the initial noise
        and then the noise of every step, so the seed controls all randomness. On CUDA the 50 steps are
        replayed as one captured CUDA graph (about 400 small kernels would otherwise cost more in
        launches than in arithmetic); set ``use_cuda_graph = False`` to run them eagerly.
        """
        torch = _torch()
        noise = self.draw_noise(n, generator=generator)
        if self.device.type == "cuda" and self.use_cuda_graph:
            out = self._graph_sample(noise, conditioning, n)
            if out is not None:
                return out
        with torch.inference_mode():
            return (
                self._reverse(noise.to(self.device), conditioning.per_step).cpu().numpy().astype(np.float64)
            )

    def _graph_sample(self, noise, conditioning: Conditioning, n: int) -> np.ndarray | None:
        from wam.train.cuda_graph import StaticGraph

        torch = _torch()
        graph = self._graphs.get(n)
        try:
            if graph is None:
                graph = StaticGraph(
                    lambda x, shift: self._reverse(x, Conditioning(shift).per_step),
                    [torch.zeros(noise.shape, device=self.device), torch.zeros_like(conditioning.tensor)],
                    warmup=2,  # kernels and allocator warm outside the capture
                    context=torch.inference_mode,
                    non_blocking=True,
                )
                self._graphs[n] = graph
            with torch.inference_mode():
                return graph(noise, conditioning.tensor).cpu().numpy().astype(np.float64)
        except RuntimeError as err:  # capture unsupported here: run eagerly from now on
            import warnings

            warnings.warn(
                f"CUDA-graph sampling disabled ({err}); sampling eagerly", RuntimeWarning, stacklevel=2
            )
            self.use_cuda_graph = False
            self._graphs.clear()
            return None

    def sample_with_scheduler(
        self, height_m: np.ndarray, rho: float, fill: float, n: int, *, generator
    ) -> np.ndarray:
        """Reference sampler: the plain network and ``DDPMScheduler.step`` with the same generator
        (slow; tests check :meth:`sample` against it)."""
        torch = _torch()
        T = self.config.num_train_timesteps
        sched = _scheduler(self.config)
        sched.set_timesteps(T)
        z = torch.as_tensor(self.prepare_height(height_m), device=self.device)[None].expand(n, -1, -1)
        cond = torch.tensor([[rho, fill]], dtype=torch.float32, device=self.device).expand(n, 2)
        with torch.inference_mode():
            x = torch.randn((n, ACTION_DIM), generator=generator, dtype=torch.float32).to(self.device)
            for t in sched.timesteps:
                k = torch.full((n,), int(t), device=self.device)
                eps = self.net(x, k, z, cond)
                x = sched.step(eps, int(t), x, generator=generator).prev_sample
            return x.clamp(-1.0, 1.0).cpu().numpy().astype(np.float64)


@dataclass
class ProposalData:
    """Training transitions of the proposal model (training split only).

    Attributes:
        height_m: Pre-scoop workspace heights on the model grid ``(N, cells, cells)`` [m], float16 to
            keep large stores in memory.
        action: Executed normalized actions ``(N, 7)``.
        rho: Remaining-volume ratio before the scoop ``(N,)``.
        fill: Observed fill fraction ``V_t / C`` ``(N,)``.
        episode: Episode id of each transition ``(N,)``.
    """

    height_m: np.ndarray
    action: np.ndarray
    rho: np.ndarray
    fill: np.ndarray
    episode: np.ndarray

    def __post_init__(self):
        n = len(self.action)
        if self.action.shape != (n, ACTION_DIM):
            raise InputError(f"proposal data: action must have shape (N, 7), got {self.action.shape}")
        for name in ("rho", "fill", "episode"):
            if getattr(self, name).shape != (n,):
                raise InputError(
                    f"proposal data: {name} must have shape ({n},), got {getattr(self, name).shape}"
                )
        if self.height_m.shape[0] != n:
            raise InputError(f"proposal data: {self.height_m.shape[0]} heights for {n} actions")

    def __len__(self) -> int:
        return len(self.action)

    @classmethod
    def from_store(
        cls,
        path: str | Path,
        *,
        capacity_m3: float = 6.0,
        split: str = "train",
        cells: int = CONDITION_CELLS,
        chunk: int = 512,
    ) -> ProposalData:
        """Read the transitions of one split of a sample store whose ``height`` covers the whole
        workspace (a Global-60 store: 300 x 300 cells, world-fixed frame)."""
        from wam.schemas.store import SampleStore

        store = SampleStore.open(path)
        size_m = store.roi_size_m
        if abs(size_m - CONDITION_EXTENT_M) > 1e-6 or store.roi_cells % cells:
            raise StoreError(
                f"{path}: the proposal model needs a Global-60 store (world-fixed 60 m heights over Omega); "
                f"this store's ROI is {size_m:g} m over {store.roi_cells} cells"
            )
        pose = store.read("roi_pose")
        if pose.size and np.any(np.abs(pose[:, 2]) > 1e-6):
            raise StoreError(
                f"{path}: height is not world-fixed (roi_pose heading varies); use a Global-60 store"
            )
        keep = store.split_indices(split)
        if len(keep) == 0:
            raise StoreError(f"{path}: no samples in the {split!r} split")
        capacity = store.bucket_capacity_m3 or capacity_m3
        action = store.read("action", keep).astype(np.float64)
        vol = store.read("volume", keep).astype(np.float64)
        rho = store.read("remaining_ratio", keep).astype(np.float64)
        ok = (
            np.all(np.isfinite(action), axis=1)
            & store.read("volume_valid", keep).astype(bool)
            & np.isfinite(rho)
        )
        keep, action, vol, rho = keep[ok], action[ok], vol[ok], rho[ok]
        if len(keep) == 0:
            raise StoreError(
                f"{path}: no {split} sample has an action, a loaded volume and a remaining ratio"
            )
        heights = np.empty((len(keep), cells, cells), dtype=np.float16)
        for s in range(0, len(keep), chunk):
            block = store.read("height", keep[s : s + chunk])
            heights[s : s + chunk] = downsample_height(block, cells=cells).astype(np.float16)
        return cls(heights, action, rho, vol / capacity, store.read("episode", keep).astype(np.int64))


@dataclass(frozen=True)
class ProposalTrainConfig:
    """Two-stage training schedule.

    Attributes:
        coverage_steps: Gradient steps of coverage pretraining.
        finetune_steps: Gradient steps of productive fine-tuning.
        batch_size: Transitions per step.
        lr: AdamW learning rate of pretraining (fine-tuning uses ``lr * finetune_lr_scale``).
        weight_decay: AdamW weight decay.
        finetune_lr_scale: Learning-rate factor of the fine-tuning stage.
        boost: Fine-tuning multiplies the sampling probability of stratum s by ``boost ** s``.
        seed: Seed of initialization and sampling.
    """

    coverage_steps: int = 20_000
    finetune_steps: int = 5_000
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-4
    finetune_lr_scale: float = 0.3
    boost: float = 1.6
    seed: int = 0
    extra: dict = field(default_factory=dict)


def stage_weights(data: ProposalData, *, stage: str, boost: float = 1.6) -> tuple[np.ndarray, np.ndarray]:
    """Sampling probabilities and loss weights ``(N,), (N,)`` of one training stage.

    ``coverage``: probability ``1 / |episode|`` (episode-balanced), loss weight ``1 / f_s`` (inverse
    stratum frequency under that sampling), normalized to mean 1 under the sampling.
    ``finetune``: probability ``(1 / |episode|) (1 / f_s) boost^s`` (all strata kept, higher ones
    raised), unit loss weights.
    """
    _, ep_inv, ep_counts = np.unique(data.episode, return_inverse=True, return_counts=True)
    p = 1.0 / ep_counts[ep_inv]
    p = p / p.sum()
    s = strata(data.fill)
    freq = np.bincount(s, weights=p, minlength=N_STRATA)
    inv = np.where(freq > 0, 1.0 / np.maximum(freq, 1e-12), 0.0)
    if stage == "coverage":
        w = inv[s]
        w = w / np.sum(p * w)
        return p, w
    if stage == "finetune":
        q = p * inv[s] * boost ** s.astype(np.float64)
        return q / q.sum(), np.ones(len(p))
    raise ValueError(f"unknown stage {stage!r} (coverage or finetune)")


def train_proposal(
    data: ProposalData,
    *,
    train: ProposalTrainConfig = ProposalTrainConfig(),
    config: DiffusionConfig | None = None,
    device: str = "auto",
    progress: bool | None = None,
    log=None,
) -> ProposalModel:
    """Train the proposal DDPM on ``data`` (coverage pretraining, then productive fine-tuning)."""
    torch = _torch()
    from wam.progress import progress_bar

    if len(data) == 0:
        raise InputError("proposal data: no training transitions")
    hm = np.asarray(data.height_m, dtype=np.float32)
    finite = hm[np.isfinite(hm)]
    base = config or DiffusionConfig()
    cfg = DiffusionConfig(
        **{
            **asdict(base),
            "cells": hm.shape[-1],
            "height_mean_m": float(finite.mean()) if finite.size else 0.0,
            "height_std_m": float(max(finite.std(), 1e-3)) if finite.size else 1.0,
        }
    )
    torch.manual_seed(train.seed)
    model = ProposalModel(cfg, device=device)
    net, dev = model.net, model.device
    net.train()
    sched = model.scheduler
    a_bar = sched.alphas_cumprod.to(torch.float32).to(dev)
    heights = torch.as_tensor(data.height_m).to(dev)  # float16 on the device; cast per batch
    actions = torch.as_tensor(np.clip(data.action, -1, 1), dtype=torch.float32, device=dev)
    cond = torch.as_tensor(np.stack([data.rho, data.fill], axis=1), dtype=torch.float32, device=dev)
    gen = torch.Generator(device="cpu").manual_seed(train.seed)
    T = cfg.num_train_timesteps
    history = []
    show = progress if progress is not None else None
    for stage, steps, lr in (
        ("coverage", train.coverage_steps, train.lr),
        ("finetune", train.finetune_steps, train.lr * train.finetune_lr_scale),
    ):
        if steps <= 0:
            continue
        p, w = stage_weights(data, stage=stage, boost=train.boost)
        p_t = torch.as_tensor(p, dtype=torch.float64)
        w_t = torch.as_tensor(w, dtype=torch.float32, device=dev)
        opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=train.weight_decay)
        lr_sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps, eta_min=lr * 0.05)
        t0, run = time.perf_counter(), 0.0
        bar = progress_bar(
            range(steps),
            desc=f"proposal {stage}",
            disable=(not show) if show is not None else None,
            leave=False,
        )
        for i in bar:
            idx = torch.multinomial(p_t, train.batch_size, replacement=True, generator=gen).to(dev)
            a0 = actions[idx]
            k = torch.randint(0, T, (len(idx),), generator=gen).to(dev)
            eps = torch.randn(a0.shape, generator=gen).to(dev)
            ab = a_bar[k][:, None]
            xk = ab.sqrt() * a0 + (1 - ab).sqrt() * eps  # = DDPMScheduler.add_noise
            pred = net(xk, k, heights[idx].float(), cond[idx])
            loss = (w_t[idx] * ((pred - eps) ** 2).mean(dim=1)).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()
            lr_sched.step()
            run = loss.item() if i == 0 else 0.98 * run + 0.02 * loss.item()
            if i % 200 == 0:
                bar.set_postfix(loss=f"{run:.4f}")
        history.append(
            {"stage": stage, "steps": steps, "final_loss_ema": run, "seconds": time.perf_counter() - t0}
        )
        if log is not None:
            log(f"proposal {stage}: {steps} steps, loss {run:.4f}, {time.perf_counter() - t0:.1f} s")
    net.eval()
    model.meta = {
        "train": asdict(train),
        "history": history,
        "n_transitions": len(data),
        "n_episodes": len(np.unique(data.episode)),
    }
    return model
