"""The SAC baseline (paper: "SAC Baseline, Metrics, and Evaluation Control").

stable-baselines3 SAC on the gym environment ``wam/MinSlope-v0`` (231-D observation: a 15 x 15
downsampled height map and six context variables, all scaled to ``[-1, 1]``; the 7-D normalized
action; the paper's per-scoop reward), with the paper's settings: actor and critics of two 256-unit
layers, learning rate 3e-4, batch 256, discount 0.995, target smoothing 0.005, a 250k-transition replay
buffer, 20k warm-up steps, one gradient update per environment step, 300k steps, resets over the 24
training geometries x 4 materials. Evaluation uses the deterministic final checkpoint.

Training is resumable and time-boxable: ``sac_latest.zip`` + ``replay_buffer.pkl`` + ``progress.json``
are written every ``save_every`` steps and when the time budget runs out; a later call continues from
them. ``sac_final.zip`` appears once ``total_steps`` are done.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from wam.errors import InputError

__all__ = ["ENV_ID", "SacActor", "SacSettings", "make_gym_env", "observation_of", "train_sac"]

ENV_ID = "wam/MinSlope-v0"
FINAL = "sac_final.zip"
LATEST = "sac_latest.zip"
BUFFER = "replay_buffer.pkl"
PROGRESS = "progress.json"


@dataclass(frozen=True)
class SacSettings:
    """The paper's SAC hyper-parameters (defaults) and the run length.

    Attributes:
        total_steps: Environment interactions (300k).
        learning_rate: Adam learning rate of actor, critics and temperature.
        batch_size: Replay minibatch.
        gamma: Discount factor.
        tau: Target-network smoothing coefficient.
        buffer_size: Replay-buffer capacity [transitions].
        learning_starts: Warm-up steps of uniform random actions before updates.
        hidden: Units of each of the two hidden layers of actor and critics.
        seed: Seed of the networks, the warm-up actions and the resets.
        save_every: Steps between resumable checkpoints.
    """

    total_steps: int = 300_000
    learning_rate: float = 3e-4
    batch_size: int = 256
    gamma: float = 0.995
    tau: float = 0.005
    buffer_size: int = 250_000
    learning_starts: int = 20_000
    hidden: int = 256
    seed: int = 0
    save_every: int = 25_000


def _gym_module():
    try:
        import wam.datagen.minslope.gym_env as gym_env
    except ImportError as err:  # pragma: no cover - depends on the MinSlope package
        raise InputError(f"the SAC baseline needs wam.datagen.minslope.gym_env ({err})") from err
    return gym_env


def make_gym_env(**kwargs):
    """``gymnasium.make("wam/MinSlope-v0", **kwargs)`` (the module registers the id on import)."""
    import gymnasium as gym

    _gym_module()
    return gym.make(ENV_ID, **kwargs)


def observation_of(env) -> np.ndarray:
    """The 231-D SAC observation of a :class:`~wam.datagen.minslope.MinSlopeEnv`'s current state, built
    by the gym environment's own function (so training and closed-loop evaluation see the same)."""
    gym_env = _gym_module()
    for name in ("observation_of", "observation", "observe", "make_observation"):
        fn = getattr(gym_env, name, None)
        if callable(fn):
            return np.asarray(fn(env), dtype=np.float32)
    raise InputError("wam.datagen.minslope.gym_env has no observation function for a MinSlopeEnv")


class SacActor:
    """The deterministic actor of a trained SAC checkpoint, acting on a ``MinSlopeEnv``."""

    def __init__(self, model):
        self.model = model

    @classmethod
    def load(cls, path: str | Path, *, device: str = "auto") -> SacActor:
        """Load ``path`` (a ``.zip`` or a run directory holding ``sac_final.zip``)."""
        from stable_baselines3 import SAC

        path = Path(path)
        if path.is_dir():
            path = path / FINAL
        if not path.is_file():
            raise InputError(f"{path}: no SAC checkpoint (train one with `wam plan train-sac`)")
        return cls(SAC.load(str(path), device=device))

    def act(self, env) -> np.ndarray:
        action, _ = self.model.predict(observation_of(env), deterministic=True)
        return np.clip(np.asarray(action, dtype=np.float64).reshape(-1), -1.0, 1.0)


def train_sac(
    out_dir: str | Path,
    *,
    settings: SacSettings = SacSettings(),
    device: str = "auto",
    time_budget_s: float | None = None,
    env_kwargs: dict | None = None,
    progress: bool | None = None,
    log=print,
) -> dict:
    """Train (or resume) SAC in ``out_dir``; returns the progress record (``steps``, ``done``...)."""
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    prog_path = out / PROGRESS
    record = json.loads(prog_path.read_text()) if prog_path.is_file() else {"steps": 0, "done": False}
    if record.get("done") and record.get("steps", 0) >= settings.total_steps and (out / FINAL).is_file():
        log(f"train-sac: {out / FINAL} already complete ({record['steps']} steps)")
        return record
    env = Monitor(make_gym_env(**(env_kwargs or {})))
    env.reset(seed=settings.seed)
    if (out / LATEST).is_file():
        model = SAC.load(str(out / LATEST), env=env, device=device)
        if (out / BUFFER).is_file():
            model.load_replay_buffer(str(out / BUFFER))
        log(f"train-sac: resuming at {model.num_timesteps} steps")
    else:
        model = SAC(
            "MlpPolicy",
            env,
            learning_rate=settings.learning_rate,
            buffer_size=settings.buffer_size,
            learning_starts=settings.learning_starts,
            batch_size=settings.batch_size,
            tau=settings.tau,
            gamma=settings.gamma,
            train_freq=1,
            gradient_steps=1,
            policy_kwargs={"net_arch": [settings.hidden, settings.hidden], "activation_fn": torch.nn.ReLU},
            seed=settings.seed,
            device=device,
            verbose=0,
        )
    t0 = time.perf_counter()

    def save(done: bool):
        model.save(str(out / LATEST))
        model.save_replay_buffer(str(out / BUFFER))
        rec = {
            "steps": int(model.num_timesteps),
            "done": done,
            "settings": asdict(settings),
            "episodes": len(env.get_episode_rewards()),
            "recent_return": float(np.mean(env.get_episode_rewards()[-20:]))
            if env.get_episode_rewards()
            else None,
        }
        if done:
            model.save(str(out / FINAL))
        prog_path.write_text(json.dumps(rec, indent=2))
        return rec

    class _Box(BaseCallback):
        """Checkpoints every ``save_every`` steps; stops (resumably) when the time budget is spent."""

        def __init__(self):
            super().__init__()
            self.last = model.num_timesteps

        def _on_step(self) -> bool:
            if self.num_timesteps - self.last >= settings.save_every:
                self.last = self.num_timesteps
                rec = save(False)
                log(f"train-sac: {rec['steps']} steps, recent return {rec['recent_return']}")
            return time_budget_s is None or time.perf_counter() - t0 < time_budget_s

    remaining = settings.total_steps - int(model.num_timesteps)
    if remaining > 0:
        model.learn(
            total_timesteps=remaining, callback=_Box(), reset_num_timesteps=False, progress_bar=bool(progress)
        )
    finished = int(model.num_timesteps) >= settings.total_steps
    record = save(finished)
    log(
        f"train-sac: {record['steps']}/{settings.total_steps} steps "
        f"({'final checkpoint written' if finished else 'resumable'}) in {time.perf_counter() - t0:.0f} s"
    )
    env.close()
    return record
