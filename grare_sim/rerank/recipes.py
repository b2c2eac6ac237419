"""GraRe training recipes: the schedules ``grare-sim train --recipe`` names (paper Table optimization_hparams)."""

from __future__ import annotations

from dataclasses import dataclass

from grare_sim.errors import ConfigError, unknown

__all__ = ["TrainRecipe", "RECIPES", "get_recipe", "SEEDS"]

#: Paper's initialisation seeds (Table optimization_hparams).
SEEDS = (7, 11, 13)


@dataclass(frozen=True)
class TrainRecipe:
    """Training schedule. Optimiser fields default to the paper's (Table optimization_hparams).

    ``frames`` / ``suite`` are the dataset the recipe is meant for (what
    ``grare-sim dataset`` should generate); ``train`` uses whatever data it is given.
    """

    name: str
    max_epochs: int
    patience: int  # early stopping [epochs without a better validation L_quality]
    frames: int  # recommended dataset size [frames]
    suite: str = "train"
    batch_candidates: int = 2048  # paper: batch size 2048
    lr: float = 2e-4
    weight_decay: float = 1e-4
    grad_clip: float = 1.0
    sched_patience: int = 4
    sched_factor: float = 0.7
    min_lr: float = 1e-5
    min_epochs: int = 0  # no early stop before this many epochs

    def __post_init__(self):
        if self.max_epochs < 1 or self.patience < 1 or self.batch_candidates < 1 or self.frames < 1:
            raise ConfigError(f"recipe {self.name!r}: max_epochs, patience, batch_candidates and frames must be >= 1")


#: ``paper``: Table optimization_hparams (dataset: the 400 train scenes x 10 views).
#: ``fast``: sized for 60 minutes on 2 CPU cores including dataset generation, with the object asset
#: cache already built (``grare-sim assets --split seen``; cold, the first scenes also build their
#: objects: ~5 s per YCB object, ~3 s per blob / cup, about 27 CPU-min for the 1030 seen objects).
#: fast = 1600 frames (400 scenes x 4 views, 300 candidates each, ~480 k candidates): data ~14 min,
#: an epoch ~100 s uncontended, at most 26 epochs -> under an hour on 2 cores (CHANGELOG has the
#: measurements that sized it).
RECIPES = {
    "paper": TrainRecipe("paper", max_epochs=40, patience=10, frames=4000),
    "fast": TrainRecipe("fast", max_epochs=26, patience=5, frames=1600),
}


def get_recipe(recipe) -> TrainRecipe:
    if isinstance(recipe, TrainRecipe):
        return recipe
    if recipe not in RECIPES:
        raise unknown("training recipe", recipe, RECIPES)
    return RECIPES[recipe]
