"""Behaviour cloning of the 2019 human trials in plain torch (no Ray): the BC and H_proxy models.

Carroll et al. (2019) clone two human models per layout from the human-human trials:

- **BC**, fitted on the *train* split: the human model the robot may learn from (PPO_BC's partner,
  the Bayes-Nash human types).
- **H_proxy**, fitted on the *test* split, i.e. on other people: a stand-in for a new human, used
  **for evaluation only**. Nothing that is trained may see it, or the evaluation is no longer
  against unseen humans.

Reading order: ``data`` (the rows and the held-out games), ``fit`` (the loop), ``report`` (files
and metadata), ``command`` (``bnash train bc``). Settings follow the 2019 BC (REFERENCE §4): an
MLP 64-64 on the 2019 ``featurize_state`` features, Adam lr 1e-3, batch 64, up to 100 epochs, 15%
of the games held out, early stopping. Humans take STAY about 72% of the time, so a model that
always waits already scores ~0.72 accuracy; the non-STAY accuracy says whether the clone learned
anything.
"""

from bnash.train.bc.command import MODEL_SPLITS, check_config, train_human_model, train_human_models
from bnash.train.bc.data import BCDataset, ValidationSplit, class_balance, concat_datasets, human_dataset, split_validation
from bnash.train.bc.fit import FitResult, Scores, fit_bc, score

__all__ = [
    "MODEL_SPLITS",
    "BCDataset",
    "FitResult",
    "Scores",
    "ValidationSplit",
    "check_config",
    "class_balance",
    "concat_datasets",
    "fit_bc",
    "human_dataset",
    "score",
    "split_validation",
    "train_human_model",
    "train_human_models",
]
