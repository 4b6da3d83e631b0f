"""wam: World-Action Models for wheel-loader pile excavation.

Data flows one way: simulator or log (:mod:`wam.datagen`, :mod:`wam.adapters`) -> sample store
(:mod:`wam.schemas`) -> dataset (:mod:`wam.datasets`) -> world model (:mod:`wam.train`) -> planner
(:mod:`wam.plan`). The geometry every domain shares lives once in :mod:`wam.geometry`.

The names a user needs are here, each a re-export of its one canonical home (below); they load on
first use, so ``import wam`` imports neither torch nor a simulator::

    import wam
    store = wam.SampleStore.open("minslope.zarr")       # read a store
    model = wam.WorldModel.load("runs/dignet-l")         # a trained world model
    env = wam.MinSlopeEnv(pile, material, seed=0)         # a domain to plan on (a wam.PlanningEnv)
"""

from __future__ import annotations

__version__ = "0.1.0"

# public name -> its canonical module
_EXPORTS: dict[str, str] = {
    # the sample and the store
    "HeightGrid": "wam.geometry.grid",
    "BucketTrajectory": "wam.geometry.trajectory",
    "make_sample": "wam.adapters.core",
    "StoreWriter": "wam.schemas.store",
    "SampleStore": "wam.schemas.store",
    # world models
    "MODELS": "wam.train.models",
    "build_model": "wam.train.models",
    "register_model": "wam.train.models",
    "TrainConfig": "wam.train.config",
    "WorldModel": "wam.train.checkpoint",
    # environments and planning
    "MinSlopeEnv": "wam.datagen.minslope.env",
    "MinSlopeGymEnv": "wam.datagen.minslope.gym_env",
    "PlanningEnv": "wam.plan.protocol",
    "make_policy": "wam.plan.policies",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'wam' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
