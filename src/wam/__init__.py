"""wam: World-Action Models for wheel-loader pile excavation.

Data flows one way: simulator or log (:mod:`wam.datagen`, :mod:`wam.adapters`) -> sample store
(:mod:`wam.schemas`) -> dataset (:mod:`wam.datasets`) -> world model (:mod:`wam.train`) -> planner
(:mod:`wam.plan`). The geometry every domain shares lives once in :mod:`wam.geometry`.
"""

__version__ = "0.1.0"
__all__ = ["__version__"]
